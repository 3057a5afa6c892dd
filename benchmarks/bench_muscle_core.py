"""Benchmark of the numpy Millard muscle core (flycompile.muscle).

Times the rigid-tendon tendon-force evaluation for
  * 15 muscles x 10,000 states, and
  * a batch of 300 parameter sets x 15 muscles x 225 frames,
plus the full state, the affine (active, passive) split and activation
integration for the batch.  Uses the 15 muscles of the paper's fly model, the
repository's copy (specs/drosophila/source/flymimic_best_combined.osim); stops
if it is missing.  Run:
    python benchmarks/bench_muscle_core.py
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from _timing import best_of  # noqa: E402 (benchmarks/ is the script's folder)

from flycompile.muscle import MuscleParams, force_coefficients, integrate_activation, muscle_state, tendon_force

REAL_MODEL = Path(__file__).resolve().parent.parent / "specs" / "drosophila" / "source" / "flymimic_best_combined.osim"
FIELDS = ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "max_contraction_velocity",
          "pennation_angle_at_optimal", "fiber_damping", "activation_time_constant",
          "deactivation_time_constant", "minimum_activation")


def fly_params() -> MuscleParams:
    if not REAL_MODEL.is_file():
        raise SystemExit(f"the paper's model is missing: {REAL_MODEL} (bundled with the repository; restore it from git)")
    muscles = list(ET.parse(REAL_MODEL).getroot().iter("Millard2012EquilibriumMuscle"))
    if not muscles:
        raise SystemExit(f"{REAL_MODEL}: no Millard2012EquilibriumMuscle")
    return MuscleParams(**{k: np.array([float(m.findtext(k)) for m in muscles]) for k in FIELDS})


def states(p: MuscleParams, shape: tuple[int, ...], rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = rng.uniform(0.0, 1.0, shape)
    length = p.tendon_slack_length + rng.uniform(0.5, 1.6, shape) * p.optimal_fiber_length
    speed = rng.uniform(-0.8, 0.8, shape) * p.optimal_fiber_length * p.max_contraction_velocity
    return a, length, speed


def report(label: str, seconds: float, n: int) -> None:
    print(f"{label:<58s} {seconds * 1e3:9.2f} ms  {seconds / n * 1e9:7.1f} ns/muscle-state")


def main() -> None:
    rng = np.random.default_rng(1)
    p = fly_params()
    n_muscles = p.shape[-1]

    a, length, speed = states(p, (10_000, n_muscles), rng)
    n = a.size
    print(f"numpy {np.__version__}; {n_muscles} muscles")
    report(f"tendon_force      {n_muscles} x 10,000 states", best_of(lambda: tendon_force(p, a, length, speed)), n)
    report(f"force_coefficients {n_muscles} x 10,000 states", best_of(lambda: force_coefficients(p, length, speed)), n)
    report(f"muscle_state      {n_muscles} x 10,000 states", best_of(lambda: muscle_state(p, a, length, speed)), n)

    n_sets, n_frames = 300, 225
    scale = rng.uniform(0.7, 1.3, (n_sets, n_muscles))
    batch = MuscleParams(**{**{k: getattr(p, k) for k in FIELDS},
                            "max_isometric_force": p.max_isometric_force * scale,
                            "optimal_fiber_length": p.optimal_fiber_length * scale}).expand_dims()
    a, length, speed = states(p, (n_frames, n_muscles), rng)  # one trajectory, shared by all sets
    a = rng.uniform(0.0, 1.0, (n_sets, n_frames, n_muscles))
    n = a.size
    label = f"{n_sets} sets x {n_muscles} muscles x {n_frames} frames"
    report(f"tendon_force      {label}", best_of(lambda: tendon_force(batch, a, length, speed), 3), n)
    report(f"force_coefficients {label}", best_of(lambda: force_coefficients(batch, length, speed), 3), n)
    report(f"muscle_state      {label}", best_of(lambda: muscle_state(batch, a, length, speed), 3), n)
    flat = batch[:, 0]  # (300, 15): the time axis is the excitation's
    report(f"integrate_activation {label}", best_of(lambda: integrate_activation(flat, a, 1 / n_frames), 3), n)


if __name__ == "__main__":
    main()
