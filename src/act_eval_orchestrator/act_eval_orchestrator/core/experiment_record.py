"""bags/<experiment>/experiment.json: the resolved config of an experiment and its hash.

One writer (`write_experiment_record`, used by `act-eval run`), one check
(`check_experiment_record`: a rerun must use the same config, since a different one under the
same name would mix results) and one reader (`load_experiment_record`, used by the report and
the audit). The file is `{"experiment_hash": sha256 hex, **ExperimentConfig.to_dict()}` as
JSON, indent 1, sorted keys, one trailing newline; an experiment with a torch policy adds
`numerics_kernels`, the float32 kernels its profile gave where the record was first written
(act_policy_node.core.numerics.probe; each episode record holds its own).
"""
from __future__ import annotations

import json
import pathlib
from typing import Any, Dict, Optional, Tuple

from act_policy_node.core import numerics
from act_sim_node.core import safe_files

from .experiment import ExperimentConfig, ExperimentError, experiment_hash
from .output_files import write_json

RECORD_FILE = "experiment.json"


def experiment_record(cfg: ExperimentConfig) -> Dict[str, Any]:
    """The record of `cfg`: its hash plus the resolved config as plain data."""
    return {"experiment_hash": experiment_hash(cfg), **cfg.to_dict()}


def _read_record(path: pathlib.Path) -> Any:
    """experiment.json's JSON value, read within the file bounds (safe_files); ValueError
    (one line) for a file that is not one."""
    try:
        return safe_files.read_json(path, ValueError)
    except ValueError as exc:
        raise ValueError(f"{path}: not a valid experiment record ({str(exc).removeprefix(f'{path}: ')})") from None


def check_experiment_record(cfg: ExperimentConfig, folder) -> None:
    """Raise ValueError (one line) if `folder` holds an experiment.json of another config;
    a folder without one passes."""
    path = pathlib.Path(folder) / RECORD_FILE
    if not path.is_file():
        return
    old = _read_record(path)
    old_hash = old.get("experiment_hash") if isinstance(old, dict) else None
    if old_hash != experiment_hash(cfg):
        raise ValueError(f"{folder} holds episodes of a different config named {cfg.name!r} "
                         f"(hash {str(old_hash)[:12]}); rename the experiment or use another "
                         f"--bags folder")


def write_experiment_record(cfg: ExperimentConfig, folder) -> pathlib.Path:
    """Create `folder`/experiment.json for `cfg` (checked first: an existing record of the
    same config is kept as it is, one of another config raises ValueError). Returns its path."""
    folder = pathlib.Path(folder)
    check_experiment_record(cfg, folder)
    path = folder / RECORD_FILE
    if not path.is_file():   # (a link there is refused by write_json, never written through)
        record = experiment_record(cfg)
        if cfg.runs_torch_policy:
            record["numerics_kernels"] = numerics.probe(cfg.numerics)
        folder.mkdir(parents=True, exist_ok=True)
        write_json(path, record, indent=1, sort_keys=True)
    return path


def hash_problem(record: Dict[str, Any], cfg: ExperimentConfig) -> Optional[str]:
    """None when `record`'s experiment_hash is the hash of the config it holds (`cfg`, read
    from it), else a sentence saying so: the file was edited after it was written."""
    recorded, actual = record.get("experiment_hash"), experiment_hash(cfg)
    if recorded == actual:
        return None
    return (f"experiment.json's recorded experiment_hash {str(recorded)[:12]} is not the hash of the "
            f"config it holds ({actual[:12]}): edited after the run")


def load_experiment_record(exp_dir) -> Tuple[Dict[str, Any], ExperimentConfig]:
    """experiment.json and the ExperimentConfig it holds; ValueError (one line) if unusable."""
    path = pathlib.Path(exp_dir) / RECORD_FILE
    if not pathlib.Path(exp_dir).is_dir():
        raise ValueError(f"{exp_dir}: no such experiment folder")
    if not path.is_file():
        raise ValueError(f"{exp_dir}: not an experiment folder (no experiment.json)")
    try:
        record = _read_record(path)
        cfg = ExperimentConfig.from_record(record)
    except (json.JSONDecodeError, UnicodeDecodeError, TypeError, AttributeError) as exc:
        raise ValueError(f"{path}: not a valid experiment record ({exc})") from None
    except ExperimentError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return record, cfg
