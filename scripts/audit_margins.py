#!/usr/bin/env python3
"""The re-policy tolerance's two margins, measured on recorded ACT bags (docs/evaluation.md).

Honest margin: the largest |command difference| when honest bags are re-policied with other
float32 kernels than they were recorded with - what an auditor on another kind of CPU sees.
Each kernel set below is emulated on this machine in a fresh process (the libraries choose
their kernels when torch loads). Forgery margin: the smallest, over bags, of the largest
|difference| a forged bag shows - the other arm's checkpoint (same seed), another training
seed's checkpoint, the other execution mode, and a 0.01 rad edit of one command - re-policied
under the recording's own kernels. A tolerance between the two passes every honest bag and
fails every forgery; the audit's default (core/audit.py) is chosen that way.

    source env.sh
    act-eval run config/experiments/encoder_ablation_demo.yaml --workers 2 --set numerics=native \
        --set name=margins_native --bags /tmp/mbags          # honest bags, this machine's kernels
    python scripts/audit_margins.py /tmp/mbags/margins_native [--bags 10]

Uses the first `--bags` bags of each arm (a copy: the audit reports the rest of the grid as
missing, which does not matter here). Prints one line per kernel set and per forgery.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile

from act_policy_node.core import numerics   # no torch: the profile's variables only

#: Kernel sets an auditor on another x86 CPU may have, emulated by the libraries' variables.
EMULATED = {
    "portable profile (AVX2; oneDNN AVX2; MKL COMPATIBLE)": dict(numerics.PORTABLE_ENVIRONMENT),
    "an AVX2 CPU, native (torch AVX2; oneDNN AVX2)": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"},
    "torch AVX2 only": {"ATEN_CPU_CAPABILITY": "avx2"},
    "an old CPU (torch default; oneDNN SSE4.1; MKL COMPATIBLE)": {
        "ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41", "MKL_CBWR": "COMPATIBLE"},
}
#: What a child's environment must not inherit: the profile's variables and their name.
PINNED = (*numerics.PORTABLE_ENVIRONMENT, numerics.PROFILE_VARIABLE)


def subset(exp_dirs, per_arm: int, out: pathlib.Path) -> list:
    """Copies of each experiment with its first `per_arm` bags per arm; their folders."""
    copies = []
    for exp in exp_dirs:
        exp = pathlib.Path(exp)
        dest = out / exp.name
        dest.mkdir(parents=True)
        shutil.copy2(exp / "experiment.json", dest / "experiment.json")
        for arm in sorted(p for p in exp.iterdir() if p.is_dir() and p.name != "logs"):
            for bag in sorted(arm.glob("seed*/pose*"), key=lambda p: (p.parent.name, int(p.name[4:])))[:per_arm]:
                shutil.copytree(bag, dest / bag.relative_to(exp))
        copies.append(dest)
    return copies


def honest(exp_dirs) -> None:
    """In this process (its environment chose the kernels): each bag's largest difference."""
    from act_eval_orchestrator.core.audit import audit_experiment

    out = {}
    for exp in exp_dirs:
        report = audit_experiment(exp, repolicy=True, tolerance=0.0)
        bad = [p for p in report.problems if p.kind in ("resim", "corrupt", "experiment", "provenance")]
        if bad:
            raise SystemExit(f"audit_margins: {exp}: {bad[0]}")
        out.update({f"{pathlib.Path(exp).name}/{k}": v for k, v in report.summary["command_differences"].items()})
    print(json.dumps(out))


def forgeries(exp_dirs) -> dict:
    """{forgery: (smallest over bags of the bag's largest difference, bag)} under this
    process's kernels (the recording's)."""
    import numpy as np
    import torch  # noqa: F401  (torch and torchvision before MuJoCo: docs/known_issues.md)
    import act_policy_node.core.inference  # noqa: F401

    from act_eval_orchestrator.core.audit import Auditor
    from act_eval_orchestrator.core.bagcheck import read_episode_bag
    from act_eval_orchestrator.core.episode_record import read_episode_record
    from act_eval_orchestrator.core.experiment import resolve_path
    from act_eval_orchestrator.core.experiment_record import load_experiment_record
    from act_eval_orchestrator.core.policy_kinds import ActRePolicy
    from act_eval_orchestrator.core.resim import replay_episode
    from act_policy_node.core.execution import ExecutionConfig

    smallest, policies = {}, {}

    def policy(checkpoint, execution):
        key = (checkpoint, repr(execution))
        if key not in policies:
            policies[key] = ActRePolicy(resolve_path(checkpoint), execution)
        return policies[key]

    def note(name, value, bag):
        if name not in smallest or value < smallest[name][0]:
            smallest[name] = (value, bag)

    for exp in exp_dirs:
        record, cfg = load_experiment_record(exp)
        auditor = Auditor(pathlib.Path(exp), record, cfg)
        for folder in sorted(pathlib.Path(exp).glob("*/seed*/pose*")):
            episode, rec = read_episode_record(folder), read_episode_bag(folder)
            arm = cfg.arm(episode["arm"])
            other_arm = next(a for a in cfg.arms if a.name != arm.name)
            seed = episode["seed"]
            other_seed = next(s for s in arm.seeds if s != seed)
            mode = arm.execution_config.mode
            other_mode = ExecutionConfig(mode="temporal_ensemble" if mode == "chunked" else "chunked")
            sim = auditor._sim(episode)
            forged = {
                "the other arm's checkpoint": policy(other_arm.checkpoints[seed], other_arm.execution_config),
                "another training seed's checkpoint": policy(arm.checkpoints[other_seed], arm.execution_config),
                f"the other execution mode ({other_mode.mode})": policy(arm.checkpoints[seed], other_mode),
            }
            rel = f"{pathlib.Path(exp).name}/{folder.relative_to(exp)}"
            for name, repolicy in forged.items():
                result = replay_episode(sim, rec, episode, repolicy, tolerance=float("inf"))
                # with no tolerance to exceed, a re-policy finding is one that cannot answer
                # (e.g. a query at a step with no images): detected whatever the difference
                note(name, float("inf") if result.repolicy else result.largest_command_difference, rel)
            edited = dict(rec, commands=dict(rec["commands"]))     # {step: (14,) command}
            edited["commands"][10] = rec["commands"][10] + np.eye(14)[0] * 0.01
            result = replay_episode(sim, edited, episode, policy(arm.checkpoints[seed], arm.execution_config))
            note("a 0.01 rad edit of command 10", result.largest_command_difference, rel)
        auditor.close()
    return smallest


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("experiments", nargs="+", help="experiment folders of honest ACT bags (bags/<name>)")
    ap.add_argument("--bags", type=int, default=10, help="bags per arm to use (default 10)")
    ap.add_argument("--forgeries-only", action="store_true", help="skip the honest margin")
    ap.add_argument("--_honest", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._honest:
        honest(args.experiments)
        return 0
    from act_sim_node.core.provenance import cpu_identity

    profiles = {json.loads((pathlib.Path(e) / "experiment.json").read_text()).get("numerics", "portable")
                for e in args.experiments}
    if len(profiles) != 1:
        raise SystemExit("audit_margins: give experiments recorded under one numerics profile")
    recorded = profiles.pop()
    print(f"machine: {json.dumps(cpu_identity())}; bags recorded under numerics {recorded}")
    with tempfile.TemporaryDirectory() as tmp:
        copies = subset(args.experiments, args.bags, pathlib.Path(tmp))
        largest_honest = 0.0
        for name, variables in ({} if args.forgeries_only else EMULATED).items():
            env = {k: v for k, v in os.environ.items() if k not in PINNED}
            env.update(variables)
            done = subprocess.run([sys.executable, __file__, "--_honest", *map(str, copies)], env=env,
                                  capture_output=True, text=True)
            if done.returncode != 0:
                print(f"audit_margins: {name}: {(done.stderr.strip().splitlines() or ['?'])[-1]}", file=sys.stderr)
                return 2
            diffs = json.loads(done.stdout.strip().splitlines()[-1])
            worst = max(diffs, key=diffs.get)
            largest_honest = max(largest_honest, diffs[worst])
            print(f"honest, audited as {name}: {sum(v == 0 for v in diffs.values())} of {len(diffs)} bags identical; "
                  f"largest |difference| {diffs[worst]:.3g} ({worst})")
        numerics.apply(recorded)
        found = forgeries(copies)
    for name, (value, bag) in found.items():
        print(f"forgery, {name}: smallest largest-|difference| over bags {value:.3g} ({bag})"
              if value != float("inf") else f"forgery, {name}: every bag a finding (the policy cannot answer)")
    smallest_forgery = min(v for v, _ in found.values())
    print(f"margins: largest honest {largest_honest:.3g}, smallest forgery {smallest_forgery:.3g} "
          f"(ratio {smallest_forgery / largest_honest:.3g})" if largest_honest else
          f"margins: every honest bag identical; smallest forgery {smallest_forgery:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
