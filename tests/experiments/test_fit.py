"""The `fit` experiment: geometry, batched SO, decoding, failures, parallel backends, checkpoint/resume, fitted spec."""

from __future__ import annotations

import copy
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("pymoo")
mujoco = pytest.importorskip("mujoco")

from flycompile import load_model  # noqa: E402
from flycompile.fit.params import Ranges  # noqa: E402
from flycompile.fit.problem import EvalSettings, JointEvaluator, Pool, Window, evaluate_population, static_opt_batch

ROOT = Path(__file__).resolve().parents[2]
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"
WALK = ROOT / "data" / "motions" / "walking.npz"
GROOM = ROOT / "data" / "motions" / "grooming_bout1.npz"
SHORT = dict(walking=[Window(str(WALK), 0.0, 0.03)], grooming=[Window(str(GROOM), 0.0, 0.03)])


@pytest.fixture(scope="module")
def model():
    return load_model(FORELEG)


@pytest.fixture(scope="module")
def fti(model):
    return JointEvaluator(model, "FTi", **SHORT)


def _random_X(space, n, seed=0):
    rng = np.random.default_rng(seed)
    X = space.xl + (space.xu - space.xl) * rng.random((n, space.n_var))
    X[0] = space.identity()
    return X


def test_joint_muscles_and_dofs(model):
    ev = JointEvaluator(model, "ThC", walking=[Window(str(WALK), 0.0, 0.01)], grooming=[])
    assert len(ev.muscle_names) == 7 and ev.dof_names == ("joint_LFCoxa_yaw", "joint_LFCoxa_pitch", "joint_LFCoxa_roll")
    assert ev.space.n_var == 7 * 7
    assert len(JointEvaluator(model, "CTr", walking=[Window(str(WALK), 0.0, 0.01)], grooming=[]).muscle_names) == 6


def test_geometry_matches_mujoco_with_moved_sites(model):
    ev = JointEvaluator(model, "ThC", walking=[Window(str(WALK), 0.0, 0.1)], grooming=[],
                        ranges=Ranges(insertion_half_width_mm=0.01, via_half_width_mm=0.01))
    X = _random_X(ev.space, 3, seed=1)
    ref = ev.refs[0]
    L, V, R = ev.geometry(X, ref)
    mm = copy.copy(ev.mj)
    for (i, k), o in ev.space.offsets(X).items():
        sid, _, pos = ev.sites[(i, k)]
        mm.site_pos[sid] = pos + o[2]
    d = mujoco.MjData(mm)
    dense = np.zeros((mm.ntendon, mm.nv))
    for t in range(0, ref.motion.n_frames, 7):
        d.qpos[ev.qa] = ref.motion.q[t]
        mujoco.mj_fwdPosition(mm, d)
        mujoco.mju_sparse2dense(dense, d.ten_J, mm.ten_J_rownnz, mm.ten_J_rowadr, mm.ten_J_colind)
        np.testing.assert_allclose(L[2, t], d.ten_length, atol=1e-12)
        np.testing.assert_allclose(R[2, t], -dense[:, ev.va[list(ev.dofs)]], atol=1e-12)
        # a joint's muscles have no moment arm about the other joints' DoFs (SO separates per joint)
        assert np.max(np.abs(dense[:, ev.va[list(ev.other)]])) < 1e-14


def test_decoding_identity_and_length_cap(model, fti):
    sp = fti.space
    x = sp.identity()
    vals = sp.values(x, np.full((1, len(sp.muscles)), 1e3))[0]
    for i, v in enumerate(sp.muscles):
        m = model.muscle(v.name)
        assert tuple(vals[i]) == (m.max_isometric_force, m.max_contraction_velocity, m.optimal_fiber_length,
                                  m.tendon_slack_length)
    capped = sp.values(x, np.full((1, len(sp.muscles)), 0.01))[0]
    assert np.all(capped[:, 2:] <= 0.95 * 0.01 + 1e-18)


def test_batched_so_solves_the_static_opt_problem(model):
    from flycompile.sim.static_opt import static_optimization

    ev = JointEvaluator(model, "CTr", walking=[Window(str(WALK), 0.0, 0.2)], grooming=[])
    X = _random_X(ev.space, 4, seed=3)
    ref = ev.refs[0]
    L, V, R = ev.geometry(X, ref)
    params = ev.space.muscle_params(model, ev.space.values(X, L.min(axis=1)))
    tau = ref.tau_net[:, list(ev.dofs)]
    a, infeasible, _, deficit = static_opt_batch(params, L, V, R, tau)
    assert np.all((deficit > 0) == (infeasible > 0)) and np.all(deficit >= 0)
    fake = SimpleNamespace(muscle_names=ev.muscle_names, dof_names=ev.dof_names)
    for p in range(len(X)):
        geo = SimpleNamespace(muscle_names=ev.muscle_names, lengths=L[p], velocities=V[p], moment_arms=R[p])
        inv = SimpleNamespace(tau_id=tau, tau_passive=np.zeros_like(tau), geometry=geo)
        so = static_optimization(fake, ref.motion, inv, geo, params=params[p])
        assert infeasible[p] == len(so.infeasible)
        cap = np.array([so.info["dof_capacity_uNmm"][d] for d in ev.dof_names])

        def cost(act):  # the SO objective in static_opt's scaling
            F = np.maximum(act * so.active_coef + so.passive_force, 0.0)
            res = (tau - np.einsum("tmd,tm->td", R[p], F)) / cap
            return np.sum(act ** 2, axis=1) + 1e4 * np.sum(np.abs(res), axis=1), F

        c_ref, F_ref = cost(so.activations)
        c_ours, F_ours = cost(a[p])
        assert np.all(c_ours <= c_ref + 1e-5)  # as good as PIQP's solution on every frame
        feas = np.setdiff1d(np.arange(len(tau)), so.infeasible)
        np.testing.assert_allclose(np.einsum("tmd,tm->td", R[p], F_ours)[feas], tau[feas],
                                   atol=1e-6 * cap.max())


def test_the_feasibility_objective_is_the_mean_so_deficit_and_rewards_strength(model):
    """objectives='paper+feasibility' appends one column: 0 for a joint whose every frame is feasible, smaller for
    stronger muscles; the paper's 2 × D columns are unchanged by it."""
    kw = dict(walking=[Window(str(WALK), 0.0, 0.1)], grooming=[])
    paper = JointEvaluator(model, "CTr", **kw, settings=EvalSettings(armature=5e-5))
    feas = JointEvaluator(model, "CTr", **kw, settings=EvalSettings(armature=5e-5, objectives="paper+feasibility"))
    sp = feas.space
    weak, strong = sp.identity(), sp.identity()
    force = [i for i, n in enumerate(sp.names) if "force" in n]
    assert force, sp.names
    weak[force] = sp.xl[force]
    strong[force] = sp.xu[force]
    X = np.stack([weak, sp.identity(), strong])
    rp, rf = paper.evaluate(X), feas.evaluate(X)
    D = len(feas.dofs)
    assert rp.F.shape == (3, 2 * D) and rf.F.shape == (3, 2 * D + 1)
    np.testing.assert_array_equal(rf.F[:, :2 * D], rp.F)
    d = rf.F[:, 2 * D]
    assert d[0] > d[1] >= d[2] >= 0, d  # 0.3x force leaves more torque unmet than the spec's, 3x less
    assert (d > 0).tolist() == (rf.infeasible_frames > 0).tolist()
    # feasibility_margin m scores muscles 1/m as strong: the spec's muscles with margin 10 score as the 0.3x-force
    # candidate without it would at 1/10; the tracking columns (the muscles' own activations) do not move
    marg = JointEvaluator(model, "CTr", **kw, settings=EvalSettings(armature=5e-5, objectives="paper+feasibility",
                                                                   feasibility_margin=10.0))
    rm = marg.evaluate(X)
    np.testing.assert_array_equal(rm.F[:, :2 * D], rp.F)
    np.testing.assert_array_equal(rm.infeasible_frames, rf.infeasible_frames)
    assert np.all(rm.F[:, 2 * D] > d) and rm.F[1, 2 * D] > d[0], (rm.F[:, 2 * D], d)


def test_a_feasibility_margin_needs_the_feasibility_objective():
    from flycompile.experiments.fit import FitConfig

    with pytest.raises(ValueError, match="objectives=paper\\+feasibility"):
        FitConfig.model_validate(_cfg(feasibility_margin=1.5))
    assert FitConfig.model_validate(_cfg(feasibility_margin=1.5, objectives="paper+feasibility")).feasibility_margin == 1.5
    with pytest.raises(ValueError, match="finite"):  # 1/inf: no active force at all
        FitConfig.model_validate(_cfg(feasibility_margin="inf", objectives="paper+feasibility"))


def test_failing_candidates_are_penalised_and_reported(model):
    ev = JointEvaluator(model, "FTi", **SHORT, settings=EvalSettings(max_speed_rad_s=1e-3, penalty=123.0))
    r = ev.evaluate(_random_X(ev.space, 3))
    assert r.failed.all() and np.all(r.F == 123.0)
    assert all("runaway speed" in s for s in r.reasons)


def test_chunking_and_dask_do_not_change_results(model, fti):
    distributed = pytest.importorskip("distributed")
    X = _random_X(fti.space, 5, seed=4)
    setup = {"model": model, "group": "FTi", **SHORT, "ranges": Ranges(), "settings": EvalSettings()}
    pool = Pool(workers=1)
    serial = evaluate_population(pool, "k1", setup, X).F
    # a batch of one chunk is the evaluator's own batch
    np.testing.assert_array_equal(evaluate_population(pool, "k1", setup, X[:4]).F, fti.evaluate(X[:4]).F)
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1",
                                       dashboard_address=None)
    try:
        pool = Pool(scheduler=cluster.scheduler_address)
        assert pool.kind == "dask" and pool.workers == 2
        np.testing.assert_array_equal(evaluate_population(pool, "k2", setup, X).F, serial)
        pool.close()
    finally:
        cluster.close()


def _cfg(**kw):
    cfg = {"joints": ["FTi"], "population": {"FTi": 6}, "warmup_generations": 2, "finetune_generations": 2,
           "walking": [{"motion": str(WALK), "duration_s": 0.03}], "grooming": [{"motion": str(GROOM), "duration_s": 0.03}],
           "workers": 1, "progress": False, "plots": False, "replay_fitted": False}
    cfg.update(kw)
    return cfg


def test_resume_after_a_crash_gives_the_uninterrupted_population(model, tmp_path):
    from flycompile.experiments.fit import Fit
    from flycompile.fit import checkpoint

    full = Fit().run(model, config=_cfg(), seed=7, outdir=tmp_path / "full")
    ck_full = checkpoint.load(tmp_path / "full" / "checkpoints" / "FTi.npz")

    class Crash(RuntimeError):
        pass

    def crash(group, gen):
        if gen == 2:
            raise Crash

    exp = Fit()
    exp.callback = crash
    with pytest.raises(Crash):
        exp.run(model, config=_cfg(), seed=7, outdir=tmp_path / "split")
    # the crashed run's checkpoint stays in its staging folder beside the results folder (flycompile.results.folder)
    from flycompile.results.folder import staging_path

    assert checkpoint.load(staging_path(tmp_path / "split") / "checkpoints" / "FTi.npz")["generation"] == 2
    res = Fit().run(model, config=_cfg(resume=True), seed=7, outdir=tmp_path / "split")
    ck = checkpoint.load(tmp_path / "split" / "checkpoints" / "FTi.npz")
    assert ck["generation"] == ck_full["generation"] == 4
    np.testing.assert_array_equal(ck["X"], ck_full["X"])
    np.testing.assert_array_equal(ck["F"], ck_full["F"])
    assert ck["n_evals"] == ck_full["n_evals"]
    assert res.summary["fit"]["evaluations"] == full.summary["fit"]["evaluations"]
    # the fitted spec extends the original, carries provenance "fitted" and loads; so does its mirror
    spec = Path(res.summary["fitted_spec"])
    text = spec.read_text()
    assert "extends:" in text and "provenance: fitted" in text
    fitted = load_model(spec)
    assert fitted.muscle_names == model.muscle_names
    comp = res.summary["fit"]["joints"]["FTi"]
    assert comp["evaluations"] == 6 * 4
    right = load_model(res.summary["mirrored_spec"])
    assert right.dof_names[-1] == "joint_RFTibia_pitch"
    assert (tmp_path / "split" / "pareto_FTi.csv").is_file()
    # a checkpoint scored with other objectives is not resumed silently
    from flycompile.errors import FlycompileError

    with pytest.raises(FlycompileError, match="still_range_deg"):
        Fit().run(model, config=_cfg(resume=True, still_range_deg=0.0), seed=7, outdir=tmp_path / "split")


def test_a_still_dof_has_no_correlation_objective():
    from flycompile.fit.problem import window_objectives

    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 200)
    ref = np.stack([0.5 * np.sin(2 * np.pi * t), np.radians(1.0) * np.sin(6 * np.pi * t)], axis=1)  # moving, still
    sim = ref[None] + 0.02 * rng.normal(size=(3, 200, 2))
    good = np.ones(200, dtype=bool)
    paper = window_objectives(ref, sim, good)
    ours = window_objectives(ref, sim, good, still_range=np.radians(5.0))
    np.testing.assert_array_equal(ours[:, :2], paper[:, :2])  # MSE unchanged
    np.testing.assert_array_equal(ours[:, 2], paper[:, 2])  # the moving DoF's 1 - r unchanged
    assert np.all(paper[:, 3] > 0.1)  # noise decorrelates the 2°-peak-to-peak DoF ...
    assert np.all(ours[:, 3] == 0.0)  # ... which no longer counts


def test_fit_with_an_armature_override_writes_it_into_the_fitted_spec(model, tmp_path):
    """The muscles are fitted for the mechanics the fit ran with, so the fitted leg carries that armature."""
    from flycompile.experiments.fit import Fit

    cfg = _cfg(armature=5e-5, warmup_generations=1, finetune_generations=0)
    res = Fit().run(model, config=cfg, seed=3, outdir=tmp_path / "arm")
    fitted = load_model(res.summary["fitted_spec"])
    assert [d.armature for d in fitted.dofs] == [5e-5] * len(model.dofs)
    assert all(d.armature == 5e-4 for d in model.dofs)  # the original spec is untouched
    assert [d.damping for d in fitted.dofs] == [d.damping for d in model.dofs]
    assert [d.range for d in fitted.dofs] == [d.range for d in model.dofs]


def test_a_fitted_spec_inside_the_results_folder_survives_the_run(model, tmp_path, monkeypatch):
    """fitted_spec=OUTDIR/x.yaml: the run's folder is swapped in when it finishes, so the spec is written into the
    staging folder that becomes OUTDIR (it was written into OUTDIR and deleted by the swap); its `extends` still
    reaches the base spec, and summary.json names it where it is; a rerun into OUTDIR is not refused."""
    from flycompile.experiments.fit import Fit

    monkeypatch.chdir(tmp_path)
    res = Fit().run(model, config=_cfg(warmup_generations=1, finetune_generations=0,
                                       fitted_spec="out/foreleg_fitted.yaml"), seed=3, outdir=Path("out"))
    spec = tmp_path / "out" / "foreleg_fitted.yaml"
    assert spec.is_file() and (tmp_path / "out" / "foreleg_fitted_right.yaml").is_file()
    assert Path(res.summary["fitted_spec"]).resolve() == spec.resolve()
    assert load_model(spec).dof_names == model.dof_names
    # the rerun of the same command: the previous run's fitted spec in OUTDIR is an output, not an input it refuses
    spec.write_text("# the previous run's\n" + spec.read_text())
    Fit().run(model, config=_cfg(warmup_generations=1, finetune_generations=0, fitted_spec="out/foreleg_fitted.yaml"),
              seed=3, outdir=Path("out"))
    assert spec.is_file() and "# the previous run's" not in spec.read_text()


@pytest.mark.parametrize("armature", [None, 5e-5])
def test_the_fitted_model_in_memory_is_the_fitted_spec(model, tmp_path, armature):
    """The fit replays its fitted leg in memory; the fitted spec it writes lowers to exactly that Model."""
    from flycompile.experiments.fit import FitConfig, _write_specs
    from flycompile.model.passive import override_passive

    rng = np.random.default_rng(1)
    values = {}
    for m in model.muscles[:4]:
        values[m.name] = {"max_isometric_force": m.max_isometric_force * rng.uniform(0.3, 3),
                          "max_contraction_velocity": m.max_contraction_velocity * rng.uniform(0.4, 2.4),
                          "optimal_fiber_length": m.optimal_fiber_length * rng.uniform(0.8, 1.2),
                          "tendon_slack_length": m.tendon_slack_length * rng.uniform(0.8, 1.2),
                          "path": [(p.name, p.body, tuple(c + rng.uniform(-5e-3, 5e-3) for c in p.pos)) for p in m.path]}
    results = {"X": {"values_best": values, "pop_size": 2, "generations": 1, "n_evals": 2}}
    config = FitConfig.model_validate(_cfg(armature=armature))
    run_model = override_passive(model, armature=armature)
    spec, right, fitted = _write_specs(model, run_model, config, results, tmp_path, [1])
    assert load_model(spec) == fitted
    assert fitted.muscles[5] == model.muscles[5] and fitted.muscles[0] != model.muscles[0]
    # the mirror comes from the species data (specs/drosophila/data/contralateral.yaml): LF -> RF
    assert load_model(right).dof_names[0] == "joint_RFCoxa_yaw"
    # a spec without that data gets no mirror unless the setting gives one
    config = FitConfig.model_validate(_cfg(armature=armature, mirror={"plane": "xy", "rename": [["LF", "LX"]]}))
    _, right, _ = _write_specs(model, run_model, config, results, tmp_path / "m", [1])
    assert load_model(right).dof_names[0] == "joint_LXCoxa_yaw"
    assert load_model(spec).name == f"{model.name}_fitted" and load_model(right).name == f"{model.name}_fitted_right"
    # a fitted spec written under another name gets a model name of its own (not the default fit's)
    config = FitConfig.model_validate(_cfg(armature=armature, fitted_spec=str(tmp_path / "r" / "foreleg_refit.yaml")))
    spec2, right2, fitted2 = _write_specs(model, run_model, config, results, tmp_path / "r", [1])
    assert fitted2.name == load_model(spec2).name == f"{model.name}_refit"
    assert load_model(right2).name == f"{model.name}_refit_right"


def test_fitted_names():
    from flycompile.experiments.fit import fitted_name

    assert fitted_name("drosophila_foreleg", "foreleg", "foreleg_fitted") == "drosophila_foreleg_fitted"
    assert fitted_name("drosophila_foreleg", "foreleg", "foreleg") == "drosophila_foreleg_fitted"
    assert fitted_name("drosophila_foreleg", "foreleg", "foreleg_refit") == "drosophila_foreleg_refit"
    assert fitted_name("drosophila_hindleg", "hindleg", "both_sides") == "drosophila_hindleg_both_sides"


def test_fit_machinery_lives_in_the_fit_package_and_the_core_check_once():
    """experiments/fit.py is the config, `_run` and the writers: the machinery is flycompile.fit's (re-exported), and
    the core-only actuation check is one validator that the experiment's config and the evaluator's settings share."""
    import flycompile.experiments.fit as exp
    from flycompile.fit import run, settings
    from flycompile.fit.problem import EvalSettings

    for name in ("JointFit", "fit_joint", "compromise_index", "decode_candidate", "CONTRALATERAL"):
        assert getattr(exp, name) is getattr(run, name)
    for name in ("WindowConfig", "PAPER_POPULATION", "PAPER_MUTATION", "PAPER_CROSSOVER", "MOTIONS"):
        assert getattr(exp, name) is getattr(settings, name)
    assert "_core_only" in vars(settings.CoreSimSettings)  # defined there, once
    for cls in (exp.FitConfig, EvalSettings, settings.FitSettings):
        assert issubclass(cls, settings.CoreSimSettings)
        assert "_core_only" not in vars(cls)  # inherited, not restated
        with pytest.raises(Exception, match="actuation must be 'core'"):
            cls(actuation="native")
    assert exp.FitConfig(actuation="core").actuation == "core"


@pytest.mark.parametrize("workers", [2, 3, 5])
def test_a_candidates_objectives_do_not_depend_on_how_the_generation_is_split(model, fti, workers):
    """Why a resume may change ``workers``/``scheduler``: a generation is evaluated in the same chunks whatever the
    pool, so its objectives are the same bits (with one chunk per worker, as before, a candidate alone in its chunk
    differed from the serial run by 3.6e-16: this test failed with 5 workers)."""

    class Split:  # a pool of `workers` that runs its chunks in this process
        def __init__(self, n):
            self.workers = n

        def map(self, fn, items, *common):
            return [fn(*common, it) for it in items]

    X = _random_X(fti.space, 6, seed=9)
    setup = {"model": model, "group": "FTi", **SHORT, "ranges": Ranges(), "settings": EvalSettings()}
    whole = evaluate_population(Pool(workers=1), "serial", setup, X)
    split = evaluate_population(Split(workers), f"split{workers}", setup, X)
    np.testing.assert_array_equal(split.F, whole.F)
    np.testing.assert_array_equal(split.failed, whole.failed)
