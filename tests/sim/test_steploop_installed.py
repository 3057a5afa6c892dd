"""The compiled step loop is part of the install: numba is a dependency, so CI must not silently skip it."""

import os


def test_compiled_loop_is_available_unless_switched_off():
    from flycompile.sim import steploop

    if os.environ.get("FLYCOMPILE_JIT", "1") in ("0", "false", "no", "off"):
        assert not steploop.available()
    else:
        import numba  # noqa: F401  (a declared dependency in pyproject.toml)

        assert steploop.available(), "numba is installed but the compiled loop is unavailable (libmujoco not found?)"
