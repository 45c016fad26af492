"""Numerics profiles: which float32 kernels a process that runs a policy may use.

torch's own CPU kernels, oneDNN's and MKL's each pick their code at run time by the CPU, and
their last bits differ: the same checkpoint on the same observation gives different action
chunks (~1e-7) on an AVX-512 and an AVX2 machine, so a bag recorded on one kind of CPU
re-ran bit for bit only on that kind (docs/evaluation.md, Determinism). A profile fixes the
kernels before torch is loaded:

    portable  every library held to code that every x86-64-v3 CPU (AVX2 + FMA, Intel or AMD)
              runs alike: torch's kernels at AVX2 (ATEN_CPU_CAPABILITY=avx2), oneDNN's JIT at
              AVX2 (ONEDNN_MAX_CPU_ISA=AVX2), MKL on its Conditional Numerical Reproducibility
              branch COMPATIBLE (MKL_CBWR=COMPATIBLE,STRICT: the one branch MKL gives alike on
              Intel and AMD; on an AMD CPU an "AVX2" branch request becomes AUTO, measured).
    native    the machine's fastest kernels (the variables above removed): bit-for-bit
              repeatable on one kind of CPU only.

The libraries read the variables once, when torch loads them, so a profile is chosen per
process before `import torch`: `apply(profile)` in this process, `environment(profile)` for a
child's environment. `kernels()` (imports torch) reports what the libraries actually run,
read from torch itself and from oneDNN's and MKL's verbose lines, and `check(profile)` refuses
a process whose kernels are not the profile's. Both go into every artefact that ran a policy.
Pure Python; imports torch only in `kernels` / `check`.
"""
from __future__ import annotations

import functools
import os
import re
import sys
import tempfile
from typing import Dict, Mapping, MutableMapping, Optional

from act_sim_node.core.provenance import read_cpuinfo

#: The profiles, the default first (chosen by measurement: docs/evaluation.md, Determinism).
PROFILES = ("portable", "native")
DEFAULT_PROFILE = "portable"
#: Environment variable naming a process's profile where no setting does (policy node, CLIs).
PROFILE_VARIABLE = "ACT_NUMERICS"
#: What `portable` sets; `native` removes these.
PORTABLE_ENVIRONMENT: Dict[str, str] = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "MKL_CBWR": "COMPATIBLE,STRICT",
}
#: What `kernels()` must report under `portable` (torch's capability, oneDNN's ISA line, MKL's CNR).
PORTABLE_KERNELS = {"torch_cpu_capability": "AVX2", "onednn_isa": "Intel AVX2", "mkl_cnr": "COMPATIBLE,STRICT"}
#: x86-64-v3's flags as /proc/cpuinfo names them (abm = lzcnt): what `portable` needs.
BASELINE_FLAGS = ("avx", "avx2", "fma", "f16c", "bmi1", "bmi2", "movbe", "abm")


class NumericsError(ValueError):
    """A profile that cannot hold in this process; one line."""


def check_profile(profile) -> str:
    """`profile` if it is one of PROFILES; NumericsError naming them otherwise."""
    if profile not in PROFILES:
        raise NumericsError(f"numerics={profile!r}: expected one of {', '.join(PROFILES)}")
    return profile


def missing_baseline(cpuinfo: Optional[str] = None) -> list:
    """BASELINE_FLAGS this CPU lacks (all of them on a non-x86 CPU or unreadable /proc/cpuinfo).
    `cpuinfo`: the text of /proc/cpuinfo, for tests."""
    flags = read_cpuinfo(cpuinfo)[1] or set()
    return [f for f in BASELINE_FLAGS if f not in flags]


def _refuse_unless_baseline(profile: str, cpuinfo: Optional[str] = None) -> None:
    if profile == "portable":
        lacking = missing_baseline(cpuinfo)
        if lacking:
            raise NumericsError(f"numerics=portable needs an x86-64-v3 CPU (AVX2, FMA); this one lacks "
                                f"{', '.join(lacking)}: use numerics=native (results hold on this kind of CPU only)")


def environment(profile: str, base: Optional[Mapping[str, str]] = None,
                cpuinfo: Optional[str] = None) -> Dict[str, str]:
    """A child process's environment for `profile`: `base` (default os.environ) with the
    PORTABLE_ENVIRONMENT variables set (portable) or removed (native), and PROFILE_VARIABLE."""
    check_profile(profile)
    _refuse_unless_baseline(profile, cpuinfo)
    env = dict(os.environ if base is None else base)
    _set(env, profile)
    return env


def _set(env: MutableMapping[str, str], profile: str) -> None:
    for name, value in PORTABLE_ENVIRONMENT.items():
        if profile == "portable":
            env[name] = value
        else:
            env.pop(name, None)
    env[PROFILE_VARIABLE] = profile


def requested_profile(env: Optional[Mapping[str, str]] = None) -> str:
    """PROFILE_VARIABLE's profile (DEFAULT_PROFILE when unset); NumericsError for another value."""
    value = (os.environ if env is None else env).get(PROFILE_VARIABLE) or DEFAULT_PROFILE
    try:
        return check_profile(value)
    except NumericsError:
        raise NumericsError(f"{PROFILE_VARIABLE}={value!r}: expected one of {', '.join(PROFILES)}") from None


def apply(profile: str) -> str:
    """Choose `profile` for this process: sets (or removes) the variables before torch loads.
    Once torch is imported the choice is made: then only the same profile is accepted (the
    process's environment says which was applied). Returns the profile; NumericsError if it
    cannot hold (another profile already in force, or a CPU without the portable baseline)."""
    check_profile(profile)
    if "torch" in sys.modules:
        current = applied_profile()
        if current != profile:
            raise NumericsError(f"numerics={profile}: torch was loaded in this process under "
                                f"{current or 'no profile'}, and its kernels are chosen at load")
        return profile
    _refuse_unless_baseline(profile)
    _set(os.environ, profile)
    return profile


def applied_profile(env: Optional[Mapping[str, str]] = None) -> Optional[str]:
    """The profile the environment holds: PROFILE_VARIABLE's, if the pinned variables agree with
    it; None where no profile was applied or the variables were changed by hand."""
    env = os.environ if env is None else env
    profile = env.get(PROFILE_VARIABLE)
    if profile == "portable" and all(env.get(k) == v for k, v in PORTABLE_ENVIRONMENT.items()):
        return profile
    if profile == "native" and not any(k in env for k in PORTABLE_ENVIRONMENT):
        return profile
    return None


def _captured_stdout(fn) -> str:
    """What `fn()` writes to file descriptor 1 (the libraries' verbose lines are C printf)."""
    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            fn()
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
        tmp.seek(0)
        return tmp.read(1 << 16).decode(errors="replace")


@functools.lru_cache(maxsize=1)
def _kernels_once() -> tuple:
    import torch

    def onednn():
        x, w = torch.zeros(1, 64, 56, 56), torch.zeros(64, 64, 3, 3)  # big enough for oneDNN
        with torch.no_grad(), torch.backends.mkldnn.verbose(torch.backends.mkldnn.VERBOSE_ON):
            torch.nn.functional.conv2d(x, w)

    def mkl():
        with torch.no_grad(), torch.backends.mkl.verbose(torch.backends.mkl.VERBOSE_ON):
            torch.zeros(8, 8) @ torch.zeros(8, 8)

    isa = re.search(r"onednn_verbose,.*?isa:([^\n]*)", _captured_stdout(onednn)) \
        if torch.backends.mkldnn.is_available() else None
    cnr = re.search(r"CNR:(\S+)", _captured_stdout(mkl)) if torch.backends.mkl.is_available() else None
    return (("profile", applied_profile()), ("torch", torch.__version__),
            ("torch_cpu_capability", torch.backends.cpu.get_cpu_capability()),
            ("onednn_isa", isa.group(1).strip() if isa else None),
            ("mkl_cnr", cnr.group(1) if cnr else None))


def kernels() -> dict:
    """What this process's float32 kernels are (imports torch; measured once per process):
    {"profile": applied_profile(), "torch": version, "torch_cpu_capability": e.g. "AVX2",
    "onednn_isa": oneDNN's ISA line, e.g. "Intel AVX2" (None without oneDNN),
    "mkl_cnr": MKL's reproducibility branch, e.g. "COMPATIBLE,STRICT" or "OFF" (None without MKL)}."""
    return dict(_kernels_once())


def check(profile: str) -> dict:
    """kernels(), after making sure they are `profile`'s (portable: PORTABLE_KERNELS; native:
    no profile variable pinning them); NumericsError naming what differs."""
    check_profile(profile)
    found = kernels()
    if found["profile"] != profile:
        raise NumericsError(f"numerics={profile}: this process was started under "
                            f"{found['profile'] or 'no profile'} ({PROFILE_VARIABLE} and the pinned variables)")
    if profile == "portable":
        wrong = [f"{k} {found[k]!r} (expected {v!r})" for k, v in PORTABLE_KERNELS.items()
                 if found[k] is not None and found[k] != v]
        if wrong:
            raise NumericsError(f"numerics=portable does not hold here: {'; '.join(wrong)}")
    return found


@functools.lru_cache(maxsize=4)
def _probe_once(profile: str) -> tuple:
    import json
    import subprocess

    done = subprocess.run([sys.executable, "-m", "act_policy_node.core.numerics", profile],
                          env=environment(profile), capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise NumericsError(f"numerics={profile}: a process under it could not report its kernels ({last})")
    return tuple(json.loads(done.stdout.strip().splitlines()[-1]).items())


def probe(profile: str) -> dict:
    """check(profile) as a fresh process started with environment(profile) reports it: what a
    policy node that this process starts under `profile` runs (measured once per process and
    profile, ~2 s: the child imports torch). NumericsError if the profile cannot hold here."""
    check_profile(profile)
    return dict(_probe_once(profile))


def _main(argv) -> int:
    """`python -m act_policy_node.core.numerics PROFILE`: apply it, print check()'s JSON."""
    import json

    try:
        profile = apply(argv[0] if argv else requested_profile())
        print(json.dumps(check(profile), sort_keys=True))
    except NumericsError as exc:
        print(f"numerics: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
