"""Numerics profiles (core/numerics.py): the variables a profile sets, the CPUs that can hold
it, a process that refuses another profile once torch is loaded, and the kernels the libraries
then report - in this process (the test session runs portable, as the nodes do by default) and
in fresh ones, the policy node's included."""
import json
import os
import pathlib
import subprocess
import sys

import pytest

from act_policy_node.core import numerics

ROOT = pathlib.Path(__file__).resolve().parents[3]
V3 = "flags\t\t: fpu sse4_2 avx f16c fma avx2 bmi1 bmi2 movbe abm\n"
AVX_ONLY = "flags\t\t: fpu sse4_2 avx\n"
ARM = "processor\t: 0\nFeatures\t: fp asimd\n"


def test_profiles_and_the_cpus_that_hold_them():
    assert numerics.DEFAULT_PROFILE == "portable" and set(numerics.PROFILES) == {"portable", "native"}
    with pytest.raises(numerics.NumericsError, match="numerics='fast': expected one of portable, native"):
        numerics.check_profile("fast")
    assert numerics.missing_baseline(V3) == []
    assert numerics.missing_baseline(AVX_ONLY) == ["avx2", "fma", "f16c", "bmi1", "bmi2", "movbe", "abm"]
    assert numerics.missing_baseline(ARM) == list(numerics.BASELINE_FLAGS)
    with pytest.raises(numerics.NumericsError, match="needs an x86-64-v3 CPU .* lacks avx2, fma") as info:
        numerics.environment("portable", {}, cpuinfo=AVX_ONLY)
    assert "\n" not in str(info.value)
    native = numerics.environment("native", {"ATEN_CPU_CAPABILITY": "avx2"}, cpuinfo=AVX_ONLY)
    assert native == {"ACT_NUMERICS": "native"}


def test_environment_sets_or_removes_the_pinned_variables():
    env = numerics.environment("portable", {"PATH": "/bin", "MKL_CBWR": "AUTO"}, cpuinfo=V3)
    assert env == {"PATH": "/bin", "ACT_NUMERICS": "portable", **numerics.PORTABLE_ENVIRONMENT}
    assert numerics.applied_profile(env) == "portable"
    native = numerics.environment("native", env, cpuinfo=V3)
    assert native == {"PATH": "/bin", "ACT_NUMERICS": "native"} and numerics.applied_profile(native) == "native"
    assert numerics.applied_profile({"ACT_NUMERICS": "portable", "MKL_CBWR": "AUTO"}) is None   # changed by hand
    assert numerics.requested_profile({}) == "portable"
    with pytest.raises(numerics.NumericsError, match="ACT_NUMERICS='x'"):
        numerics.requested_profile({"ACT_NUMERICS": "x"})


@pytest.mark.skipif(numerics.missing_baseline() != [], reason="this CPU cannot hold the portable profile")
def test_this_process_runs_portable_and_refuses_another_profile():
    import torch  # noqa: F401  (the session loaded it under conftest's profile)

    assert numerics.apply("portable") == "portable"
    with pytest.raises(numerics.NumericsError, match="torch was loaded in this process under portable") as info:
        numerics.apply("native")
    assert "\n" not in str(info.value)
    kernels = numerics.check("portable")
    assert {k: kernels[k] for k in numerics.PORTABLE_KERNELS} == numerics.PORTABLE_KERNELS
    with pytest.raises(numerics.NumericsError, match="started under portable"):
        numerics.check("native")


@pytest.mark.skipif(numerics.missing_baseline() != [], reason="this CPU cannot hold the portable profile")
def test_fresh_processes_report_their_profiles_kernels():
    native = numerics.probe("native")
    assert native["profile"] == "native" and native["torch_cpu_capability"] != "DEFAULT"
    assert numerics.probe("portable") == {**numerics.kernels(), "profile": "portable"}
    bad = subprocess.run([sys.executable, "-m", "act_policy_node.core.numerics"], capture_output=True, text=True,
                         env=dict(os.environ, ACT_NUMERICS="fast"), timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "ACT_NUMERICS='fast'" in bad.stderr
    out = subprocess.run([sys.executable, "-m", "act_policy_node.core.numerics", "native"], capture_output=True,
                         text=True, env=numerics.environment("native"), timeout=120)
    assert json.loads(out.stdout) == native


def test_the_policy_node_refuses_an_unknown_profile_with_one_line():
    proc = subprocess.run([sys.executable, str(ROOT / "scripts/bin/ros2"), "run", "act_policy_node", "policy",
                           "--ros-args", "-p", "numerics:=fast", "-p", "checkpoint:=zoo/cpu_encoder_s0/best"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert len(lines) == 1 and "numerics='fast': expected one of portable, native" in lines[0], proc.stderr
