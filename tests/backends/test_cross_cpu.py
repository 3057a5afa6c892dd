"""Compiled bytes do not depend on the CPU: every bundled spec, both targets, under several BLAS kernels.

OpenBLAS picks its kernel for the CPU (``OPENBLAS_CORETYPE`` forces one); kernels sum in different
orders and some use fused multiply-add, so a number computed through BLAS differs in its last bits
between machines.  A fresh clone on an AMD EPYC once failed the golden test this way.  Here each
kernel the installed OpenBLAS can run on this CPU compiles every bundled spec in its own
subprocess (the kernel is chosen when numpy loads), and the file bytes must agree.  The variant with
glibc's FMA code paths switched off (``GLIBC_TUNABLES``) covers libm's CPU-dependent branches.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from _data import ROOT

SPECS = ["specs/tiny/two_link.yaml", "specs/stick_insect/foreleg.yaml", "specs/drosophila/foreleg.yaml",
         "specs/drosophila/foreleg_fitted.yaml", "specs/drosophila/foreleg_fitted_right.yaml",
         "specs/drosophila/midleg.yaml", "specs/drosophila/hindleg.yaml", "specs/drosophila/fly.yaml"]

# what the subprocess prints: the kernel OpenBLAS chose, and a hash of every compiled file
PROBE = r"""
import hashlib, json, sys
import numpy as np
from threadpoolctl import threadpool_info
from flycompile import compile_model, load_model
out = {"kernel": [i.get("architecture") for i in threadpool_info() if i.get("internal_api") == "openblas"], "files": {}}
for spec in sys.argv[1:]:
    model = load_model(spec)
    for target in ("mjcf", "osim"):
        art = compile_model(model, target)
        for name, data in sorted(art.files.items()):
            if name == art.main:  # meshes are copied bytes; the model file carries every computed number
                out["files"][f"{spec}:{target}:{name}"] = hashlib.sha256(data).hexdigest()
print(json.dumps(out))
"""


def _flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    line = next((ln for ln in text.splitlines() if ln.startswith("flags")), "")
    return set(line.split(":", 1)[-1].split())


def _variants() -> dict[str, dict[str, str]]:
    """Environment overrides for each kernel this CPU can execute (a kernel needs its instruction set)."""
    flags = _flags()
    v = {"native": {}, "Prescott": {"OPENBLAS_CORETYPE": "Prescott"}, "Nehalem": {"OPENBLAS_CORETYPE": "Nehalem"},
         "glibc-no-FMA": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX2_Usable,-FMA_Usable"}}
    if "avx" in flags:
        v["Sandybridge"] = {"OPENBLAS_CORETYPE": "Sandybridge"}
    if {"avx2", "fma"} <= flags:
        v["Haswell"] = {"OPENBLAS_CORETYPE": "Haswell"}
    return v


def _probe(env_over: dict[str, str]) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "GLIBC_TUNABLES")}
    env.update(env_over)
    env["OPENBLAS_NUM_THREADS"] = "1"
    r = subprocess.run([sys.executable, "-c", PROBE, *SPECS], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_compiled_bytes_do_not_depend_on_the_blas_kernel():
    results = {name: _probe(over) for name, over in _variants().items()}
    kernels = {name: tuple(r["kernel"]) for name, r in results.items()}
    # the check is only meaningful if at least two different kernels ran
    assert len(set(kernels.values())) >= 2, kernels
    ref_name, ref = "native", results["native"]["files"]
    assert len(ref) == 2 * len(SPECS)
    for name, r in results.items():
        diff = sorted(k for k in ref if r["files"].get(k) != ref[k])
        assert not diff, f"kernel {name} ({kernels[name]}) compiles different bytes than {ref_name} for: {diff}"
