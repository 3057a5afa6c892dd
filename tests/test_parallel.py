"""The one pool (flycompile.parallel): the same results in this process and in local worker processes; a failed
task's exception is kept in its future in every mode."""

from __future__ import annotations

import math

import pytest

from flycompile.parallel import Pool


def _f(scale, x):
    if x < 0:
        raise ValueError(f"negative {x}")
    return scale * math.sqrt(x)


@pytest.mark.parametrize("workers,kind", [(1, "serial"), (2, "processes")])
def test_map_and_submit(workers, kind):
    with Pool(workers=workers, start_method="spawn" if workers > 1 else None) as pool:
        assert pool.kind == kind and pool.workers == workers
        assert pool.map(_f, [0.0, 1.0, 4.0, 9.0], 2.0) == [0.0, 2.0, 4.0, 6.0]
        good, bad = pool.submit(_f, 3.0, 4.0), pool.submit(_f, 1.0, -1.0)
        assert good.result() == 6.0
        with pytest.raises(ValueError, match="negative -1.0"):
            bad.result()
        assert good.done() and bad.done()


def test_rl_and_fit_share_it():
    """rl and the fit use this pool; rl imports no experiment (the layers import downward)."""
    import subprocess
    import sys

    code = ("import sys, flycompile.rl.study, flycompile.fit.problem as p, flycompile.parallel as q; "
            "assert p.Pool is q.Pool; "
            "bad = [m for m in sys.modules if m.startswith('flycompile.experiments')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
