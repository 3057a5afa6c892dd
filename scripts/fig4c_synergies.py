"""Fig. 4C side by side (issue 17, item 5): muscle synergies of walking and grooming in three settings.

VAF for k = 1..6 and the number of synergies for 90 % VAF, per behaviour (walking; grooming = the bouts given,
concatenated in time; and both combined), by the project's own code: the ``replay`` experiment (inverse dynamics
and static optimisation only, ``forward=false``) on each motion, then the ``synergy`` experiment on those replay
folders.  The settings:

* ``paper`` -- the paper's own setting as far as the project can state it: ``specs/drosophila/foreleg.yaml`` (the
  flycompile spec of the paper's ``best_combined.osim``: same bodies, joints, muscles, checked by
  ``tests/importers/test_import_osim.py``) made the OpenSim peer (:func:`flycompile.model.peer.osim_peer`: no
  armature, damping or joint stiffness, as the ``.osim`` has none), static optimisation as OpenSim 4.6 formulates
  it (``passive_muscle_forces=false``: the optimiser overrides each muscle's force by a·F_active), OpenSim's own
  derivatives of the angles (``derivatives=opensim``: natural quintic splines, as its AnalyzeTool), and reserve
  actuators on every DoF (``--paper-reserves``, µN·mm) so that every frame has activations.  SO only: no
  forward dynamics.
* ``bundled`` -- ``specs/drosophila/foreleg_fitted.yaml`` with the replay's defaults (its armature 5e-5, the spec's
  joint damping and stiffness, passive fibre forces in SO, the motion file's derivatives, no reserves) and the
  synergy experiment's defaults (SO-infeasible frames excluded).
* ``refit`` -- as ``bundled`` on the spec given by ``--refit``.

The synergy settings are the experiment's defaults in every setting (k_max 6 here, NNDSVDa + 4 seeded restarts,
no per-muscle normalisation, uncentred VAF); ``--investigate`` reruns the paper setting with one choice changed
at a time (the reserves' strength, normalisation, centred VAF, joint passive properties, passive fibre forces,
derivatives, frames, bouts pooled or separate) and reports how each moves the VAF.

Files (``--out``, default ``results/fig4c``): ``fig4c.json`` (every number, the settings and the paper's claim),
``fig4c.png`` (VAF vs k per behaviour, one line per setting, the claim as reference lines), ``fig4c.md`` (the
tables printed at the end); the replay and synergy folders under ``runs/`` (reused by ``--reuse`` when the spec,
the motion's bytes and the settings are unchanged).

Run (a and b, ~3 min on one core; with the investigation ~15 min):
    python scripts/fig4c_synergies.py [--investigate]
Setting c, once the refit spec exists (the motions as arguments: the grooming IK may be regenerated):
    python scripts/fig4c_synergies.py --settings refit --refit path/to/refit.yaml --reuse \\
        --walking data/motions/walking.npz --grooming data/motions/grooming_bout{1,2,3}.npz
``--settings refit`` alone merges the refit's numbers into an existing ``fig4c.json`` (the other settings' are kept).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs" / "drosophila"
K_MAX = 6
# The reserve actuators' optimal torque in the paper setting, µN·mm.  OpenSim practice (Hicks et al. 2015, "Is my
# model good enough?") is that reserves only fill what the muscles cannot: weak enough that the muscles carry the
# torque.  On the OpenSim peer, 0.01 leaves the reserves ~1 % of the active torque on the frames the muscles can meet
# alone (walking 1.0 %, grooming bout 2 0.5 %) and 2-3 % overall; 1.0 (the README's `--set reserves=1.0`, an
# example for feasibility) is larger than the inverse-dynamics torques (peaks 0.05-0.5 µN·mm) and the reserves then
# carry 73 % of the torque with a mean activation of 0.006.  Chosen by the reserve share, before looking at the VAF;
# --investigate reports ÷10, ×10 and ×100.
PAPER_RESERVES = 0.01
PAPER_CLAIM = {"source": "Özdil, Ning et al. 2025, Fig. 4C",
               "claim": "three synergies explain > 90 % of the variance, the first > 80 % (walking and grooming)",
               "vaf_three_min": 0.9, "vaf_first_min": 0.8}

SETTINGS = {
    "paper": "the paper's OpenSim model (foreleg.yaml as its OpenSim peer: no armature, damping or joint stiffness), "
             "OpenSim's SO formulation (no passive fibre force), OpenSim's spline derivatives, reserve actuators "
             "on every DoF; SO only",
    "bundled": "foreleg_fitted.yaml with replay's defaults (armature 5e-5, joint damping and stiffness, passive fibre "
               "forces, the motion file's derivatives, no reserves; SO-infeasible frames excluded); SO only",
    "refit": "the refit spec (--refit) with replay's defaults, as 'bundled'; SO only",
}


# ----------------------------------------------------------------------------- one setting


def rel(path) -> str:
    """`path` relative to the repository when inside it (the record names no machine's folders)."""
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def setting_model(name: str, refit: Path | None, *, joint_passive: str = "none"):
    """The Model of a setting.  ``joint_passive`` (paper setting only): 'none' = the OpenSim peer (the .osim has no
    passive joint forces), 'spec' = foreleg.yaml's damping and stiffness kept with armature 0, 'all' = foreleg.yaml
    as it is (its MuJoCo armature 5e-4 too)."""
    from flycompile import load_model
    from flycompile.model.passive import override_passive
    from flycompile.model.peer import osim_peer

    if name == "paper":
        base = load_model(SPECS / "foreleg.yaml")
        if joint_passive == "none":
            return osim_peer(base)
        return override_passive(base, armature=0.0) if joint_passive == "spec" else base
    if name == "bundled":
        return load_model(SPECS / "foreleg_fitted.yaml")
    if refit is None:
        raise SystemExit("error: setting 'refit' needs --refit SPEC (the refit spec file)")
    if not Path(refit).is_file():
        raise SystemExit(f"error: --refit {refit}: no such spec file")
    return load_model(refit)


def replay_config(name: str, motion: Path, reserves: float | None, **changes) -> dict:
    """The replay experiment's settings of a setting (SO only), with ``changes`` applied."""
    cfg = {"motion": str(motion), "forward": False, "plots": False, "progress": False, "report": False}
    if name == "paper":
        cfg.update(passive_muscle_forces=False, derivatives="opensim", reserves=reserves)
    cfg.update(changes)
    return cfg


class Runs:
    """The replay and synergy folders under ``runs/``, reused (``reuse``) when nothing they depend on changed."""

    def __init__(self, root: Path, reuse: bool):
        self.root, self.reuse = root, reuse
        self.index_path = root / "index.json"
        self.index = json.loads(self.index_path.read_text()) if reuse and self.index_path.is_file() else {}

    def _save(self):
        from flycompile.io import atomic_write_text

        self.root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.index_path, json.dumps(self.index, indent=1, sort_keys=True) + "\n")

    def replay(self, model, key: str, cfg: dict) -> Path:
        from flycompile.experiments.replay import Replay

        out = self.root / "replay" / key
        stamp = {"spec": str(model.source), "spec_sha256": sha256(model.source) if model.source else None,
                 "model": model.name, "motion_sha256": sha256(cfg["motion"]), "config": cfg,
                 "passive": [[d.armature, d.damping, d.stiffness] for d in model.dofs]}
        if self.reuse and self.index.get(key) == stamp and (out / "summary.json").is_file():
            return out
        Replay().run(model, config=dict(cfg), seed=0, outdir=out)
        self.index[key] = stamp
        self._save()
        return out

    def synergy(self, model, key: str, inputs: dict, seed: int, **settings) -> dict:
        from flycompile.experiments.synergy import Synergy

        cfg = {"inputs": inputs, "k_max": K_MAX, "plots": False, "report": False, **settings}
        out = self.root / "synergy" / key
        # the inputs' own stamps (a replay folder's, or a CSV's bytes) make the stamp of this run
        sources = [q for v in inputs.values() for q in ([v] if isinstance(v, str) else v)]
        code = [sha256(ROOT / "flycompile" / d / "synergy.py") for d in ("analysis", "experiments")]
        stamp = {"config": cfg, "seed": seed, "model": model.name, "code": code,
                 "inputs": [self.index.get(Path(q).name) if Path(q).is_dir() else sha256(q) for q in sources]}
        if self.reuse and self.index.get("synergy/" + key) == stamp and (out / "summary.json").is_file():
            rec = json.loads((out / "summary.json").read_text())
            analyses, failed = rec["results"]["analyses"], [c for c in rec["checks"] if not c["passed"]]
            warnings = [f"{c['name']}: {c['text']}" for c in failed]
        else:
            r = Synergy().run(model, config=cfg, seed=seed, outdir=out)
            analyses, warnings = r.summary["analyses"], [f"{c.name}: {c.text}" for c in r.checks if not c.passed]
            self.index["synergy/" + key] = stamp
            self._save()
        return {"analyses": analyses, "warnings": warnings, "config": {k: v for k, v in cfg.items() if k != "inputs"}}


def so_notes(folder: Path) -> dict:
    """What a replay folder says about its SO: frames, infeasible frames, the reserves' share of the torque."""
    s = json.loads((folder / "summary.json").read_text())["results"]
    so = s["static_optimization"]
    return {"frames": s["motion"]["frames"], "so_infeasible": so["infeasible_frames"],
            "reserve_share": (so.get("reserve_share") or {}).get("overall")}


def run_setting(name, runs: Runs, motions: dict, refit, reserves, seed, *, tag="", model_kw=None, replay_kw=None,
                synergy_kw=None, behaviours=None, progress=None) -> dict:
    """Replay every motion of a setting (SO only) and run the synergy experiment on the folders."""
    model = setting_model(name, refit, **(model_kw or {}))
    folders, notes = {}, {}
    for stem, path in motions.items():
        key = f"{name}{tag}_{stem}"
        folders[stem] = runs.replay(model, key, replay_config(name, path, reserves, **(replay_kw or {})))
        notes[stem] = so_notes(folders[stem])
        if progress is not None:
            progress.update(1)
    if behaviours is None:
        behaviours = {"walking": ["walking"], "grooming": [s for s in motions if s != "walking"]}
    inputs = {b: [str(folders[s]) for s in stems] for b, stems in behaviours.items() if stems}
    syn = runs.synergy(model, f"{name}{tag}", inputs, seed, **(synergy_kw or {}))
    out = {"spec": rel(model.source), "model": model.name, "replay_settings": replay_config(name, "<motion>", reserves,
                                                                                           **(replay_kw or {})),
           "synergy_settings": syn["config"], "so": notes, "warnings": syn["warnings"], "behaviours": {}}
    for label, a in syn["analyses"].items():
        vaf = {int(k): float(v) for k, v in a["vaf"].items()}
        out["behaviours"][label] = {
            "frames": a["frames"], "vaf": vaf, "k_needed_90": a["k_needed"],
            "meets_claim": bool(vaf.get(3, 0) > PAPER_CLAIM["vaf_three_min"] and vaf[1] > PAPER_CLAIM["vaf_first_min"]),
            "sources": behaviours.get(label, list(motions))}
    return out


# ----------------------------------------------------------------------------- the investigation


N_VARIANTS = 17
# a frame is still when every DoF turns slower than this (rad/s, ≈ 29 °/s; 0.06° per 500 Hz frame): 0 walking frames,
# 36 % of grooming bout 2's
STILL_RAD_S = 0.5
# the investigation's NMF: NNDSVDa + 1 seeded restart (not 4) and no "combined" analysis, to fit in the time; its
# "reference" row is the paper setting with these settings, so every row compares with it
INVESTIGATION_SYNERGY = {"restarts": 1, "combined": False}


def investigate(runs: Runs, motions: dict, reserves: float, seed: int, progress) -> list[dict]:
    """The paper setting with one choice changed at a time: (what, the change, the setting's result)."""
    grooming = [s for s in motions if s != "walking"]
    variants = [
        ("reference", "the paper setting as above", {}),
        ("reserves", f"reserve optimal torque {reserves / 10:g} µN·mm (÷10)", {"reserves_": reserves / 10}),
        ("reserves", f"reserve optimal torque {reserves * 10:g} µN·mm (×10)", {"reserves_": reserves * 10}),
        ("reserves", f"reserve optimal torque {reserves * 100:g} µN·mm (×100)", {"reserves_": reserves * 100}),
        ("reserves", "no reserves; SO-infeasible frames excluded", {"reserves_": None}),
        ("reserves", "no reserves; SO-infeasible frames kept (elastic SO solution)",
         {"reserves_": None, "synergy_kw": {"exclude_infeasible": False}}),
        ("normalisation", "each muscle / its maximum", {"synergy_kw": {"normalize": "max"}}),
        ("normalisation", "each muscle / its standard deviation (unit variance)", {"synergy_kw": {"normalize": "std"}}),
        ("VAF definition", "centred (R² about each muscle's mean)", {"synergy_kw": {"vaf_definition": "centred"}}),
        ("VAF definition", "centred, each muscle / its standard deviation",
         {"synergy_kw": {"vaf_definition": "centred", "normalize": "std"}}),
        ("joint passive", "foreleg.yaml's damping 0.02 and stiffness 0.4 kept (armature 0)",
         {"model_kw": {"joint_passive": "spec"}}),
        ("joint passive", "foreleg.yaml as it is (MuJoCo armature 5e-4, damping, stiffness)",
         {"model_kw": {"joint_passive": "all"}}),
        ("SO formulation", "passive fibre force included in SO (flycompile's default)",
         {"replay_kw": {"passive_muscle_forces": True}}),
        ("derivatives", "the motion file's own derivatives instead of OpenSim's splines",
         {"replay_kw": {"derivatives": "motion"}}),
        ("frames", "IK-good samples only (the motion's mask; grooming IK frames at a bound with a large residual "
                   "left out)", {"frames": "mask"}),
        ("frames", f"moving frames only (fastest DoF >= {STILL_RAD_S:g} rad/s)", {"frames": "moving"}),
        ("bouts", "each grooming bout alone", {"behaviours": {"walking": ["walking"], **{s: [s] for s in grooming}}}),
    ]
    assert len(variants) == N_VARIANTS
    out = []
    for what, change, kw in variants:
        r = reserves if "reserves_" not in kw else kw["reserves_"]
        parts = [k for k in ("model_kw", "replay_kw") if k in kw] + (["reserves"] if "reserves_" in kw else [])
        tag = "" if not parts else "_" + hashlib.sha1(json.dumps([kw.get("model_kw"), kw.get("replay_kw"), r],
                                                                 sort_keys=True).encode()).hexdigest()[:8]
        syn_tag = tag + "_" + hashlib.sha1(json.dumps([kw.get("synergy_kw"), kw.get("behaviours"), kw.get("frames")], sort_keys=True,
                                                      default=str).encode()).hexdigest()[:6]
        res = _run_variant(runs, motions, r, seed, tag, syn_tag, kw, progress)
        out.append({"choice": what, "change": change, **res})
    return out


def _run_variant(runs, motions, reserves, seed, tag, syn_tag, kw, progress):
    model = setting_model("paper", None, **(kw.get("model_kw") or {}))
    folders, notes = {}, {}
    for stem, path in motions.items():
        key = f"paper{tag}_{stem}"
        folders[stem] = runs.replay(model, key, replay_config("paper", path, reserves, **(kw.get("replay_kw") or {})))
        notes[stem] = so_notes(folders[stem])
        progress.update(1)
    grooming = [s for s in motions if s != "walking"]
    behaviours = kw.get("behaviours") or {"walking": ["walking"], "grooming": grooming}
    sources = {s: str(folders[s]) for s in motions}
    if kw.get("frames"):
        sources = {s: str(frames_csv(runs, model, folders[s], motions[s], kw["frames"])) for s in motions}
    inputs = {b: [sources[s] for s in stems] for b, stems in behaviours.items() if stems}
    syn = runs.synergy(model, f"paper{syn_tag}", inputs, seed, **{**INVESTIGATION_SYNERGY, **(kw.get("synergy_kw") or {})})
    beh = {}
    for label, a in syn["analyses"].items():
        vaf = {int(k): float(v) for k, v in a["vaf"].items()}
        beh[label] = {"frames": a["frames"], "vaf": vaf, "k_needed_90": a["k_needed"]}
    return {"reserves_uNmm": reserves, "so": notes, "behaviours": beh, "synergy_settings": syn["config"]}


def frames_csv(runs: Runs, model, folder: Path, motion: Path, mode: str) -> Path:
    """The replay's SO activations on some frames only, as a CSV the synergy experiment reads: ``mask`` = the
    motion's good samples, ``moving`` = frames where some DoF turns at >= STILL_RAD_S (OpenSim's spline derivatives,
    as the paper setting's replay)."""
    from flycompile.io import atomic_write_text
    from flycompile.motion.formats import load_motion
    from flycompile.results.replay_files import TIME_COLUMN, read_replay
    from flycompile.results.tables import columns_text
    from flycompile.sim.static_opt import opensim_derivatives

    run = read_replay(folder)
    mo = opensim_derivatives(load_motion(str(motion), model))
    keep = np.asarray(mo.mask, dtype=bool) if mode == "mask" else np.abs(mo.qd).max(axis=1) >= STILL_RAD_S
    keep = keep & run.so_feasible  # (the motion's mask is read-only)
    path = runs.root / "frames" / f"{folder.name}_{mode}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, columns_text([TIME_COLUMN, *run.muscle_names],
                                         [run.time_s[keep], *run.activations[keep].T]))
    return path


# ----------------------------------------------------------------------------- output


def _with_int_k(record: dict) -> dict:
    """A record read back from fig4c.json with its VAF keys as the ints k the tables and the plot look up (JSON
    writes them as strings: a merged record would otherwise print "–" and plot at the wrong k)."""
    for s in [*record.get("settings", {}).values(), *(record.get("investigation") or [])]:
        for b in s.get("behaviours", {}).values():
            b["vaf"] = {int(k): v for k, v in b["vaf"].items()}
    return record


def pct(v):
    return "–" if v is None else f"{100 * v:.1f}"


def tables(record: dict) -> str:
    lines = ["# Fig. 4C side by side: VAF (%) of k synergies; n90 = synergies for 90 % VAF",
             "", f"Paper ({PAPER_CLAIM['source']}): {PAPER_CLAIM['claim']}.", "",
             "| setting | behaviour | frames | k=1 | k=2 | k=3 | k=4 | k=5 | k=6 | n90 | claim met |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in record["settings"].items():
        for label, b in s["behaviours"].items():
            v = b["vaf"]
            lines.append(f"| {name} | {label} | {b['frames']} | " + " | ".join(pct(v.get(k)) for k in range(1, 7))
                         + f" | {b['k_needed_90'] or '>6'} | {'yes' if b['meets_claim'] else 'no'} |")
    lines += ["", "SO per motion (frames, SO-infeasible frames, reserves' share of the active torque):", ""]
    for name, s in record["settings"].items():
        lines.append(f"- {name}: " + "; ".join(
            f"{m} {n['frames']} frames, {n['so_infeasible']} infeasible"
            + (f", reserves {100 * n['reserve_share']:.0f} %" if n["reserve_share"] is not None else "")
            for m, n in s["so"].items()))
    inv = record.get("investigation")
    if inv:
        labels = sorted({lab for r in inv for lab in r["behaviours"]}, key=lambda x: (x != "walking", x))
        lines += ["", "## The paper setting with one choice changed (VAF k=1 / k=3, %; n90)", "",
                  "| choice | change | " + " | ".join(labels) + " |", "|---|---|" + "---|" * len(labels)]
        for r in inv:
            cells = []
            for lab in labels:
                b = r["behaviours"].get(lab)
                cells.append("" if b is None else f"{pct(b['vaf'].get(1))} / {pct(b['vaf'].get(3))}; "
                                                  f"{b['k_needed_90'] or '>6'}")
            lines.append(f"| {r['choice']} | {r['change']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(record: dict, path: Path) -> None:
    from flycompile.results.figures import pyplot, save_png

    plt = pyplot()
    labels = []
    for s in record["settings"].values():
        labels += [lab for lab in s["behaviours"] if lab not in labels]
    fig, axes = plt.subplots(1, len(labels), figsize=(3.6 * len(labels), 3.6), sharey=True, squeeze=False)
    colours = {"paper": "tab:blue", "bundled": "tab:orange", "refit": "tab:green"}
    for ax, lab in zip(axes[0], labels):
        for name, s in record["settings"].items():
            b = s["behaviours"].get(lab)
            if b is None:
                continue
            ks = sorted(b["vaf"])
            ax.plot(ks, [100 * b["vaf"][k] for k in ks], marker="o", ms=4, color=colours.get(name), label=name)
        ax.axhline(90, color="0.35", ls="--", lw=1)
        ax.axhline(80, color="0.6", ls=":", lw=1)
        ax.plot([3], [90], marker="v", color="k", ms=7, ls="none", label="paper: k=3 > 90 %")
        ax.plot([1], [80], marker="^", color="0.4", ms=7, ls="none", label="paper: k=1 > 80 %")
        ax.set_title(lab, fontsize=9)
        ax.set_xlabel("synergies k")
        ax.set_xticks(range(1, K_MAX + 1))
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("VAF (%)")
    axes[0, 0].set_ylim(40, 100.5)
    axes[0, -1].legend(fontsize=7, loc="lower right")
    fig.suptitle("Fig. 4C side by side: SO activations, NMF (uncentred VAF)", fontsize=9)
    fig.tight_layout()
    save_png(fig, path)


# ----------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--walking", type=Path, default=ROOT / "data" / "motions" / "walking.npz")
    ap.add_argument("--grooming", type=Path, nargs="+",
                    default=[ROOT / "data" / "motions" / f"grooming_bout{i}.npz" for i in (1, 2, 3)])
    ap.add_argument("--refit", type=Path, help="the refit spec (setting 'refit')")
    ap.add_argument("--settings", nargs="+", choices=list(SETTINGS), help="default: paper bundled (+ refit with "
                    "--refit)")
    ap.add_argument("--paper-reserves", type=float, default=PAPER_RESERVES, help="reserve optimal torque of the "
                    f"paper setting, µN·mm, on every DoF (default {PAPER_RESERVES:g}: weak reserves; --investigate "
                    "shows ÷10, ×10 and ×100)")
    ap.add_argument("--investigate", action="store_true", help="also rerun the paper setting with one choice changed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reuse", action="store_true", help="reuse runs/ folders whose inputs are unchanged")
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "results" / "fig4c")
    args = ap.parse_args(argv)
    settings = args.settings or (["paper", "bundled"] + (["refit"] if args.refit else []))
    for p in [args.walking, *args.grooming]:
        if not p.is_file():
            print(f"error: motion file {p} not found", file=sys.stderr)
            return 1
    if "refit" in settings and args.refit is None:
        print("error: setting 'refit' needs --refit SPEC", file=sys.stderr)
        return 1
    if not args.paper_reserves > 0:
        print(f"error: --paper-reserves must be > 0 µN·mm, got {args.paper_reserves}", file=sys.stderr)
        return 1
    from tqdm import tqdm

    from flycompile.errors import FlycompileError
    from flycompile.io import atomic_write_text

    motions = {"walking": args.walking, **{p.stem: p for p in args.grooming}}
    if len(motions) != 1 + len(args.grooming):
        print("error: two motion files share a name (their stems label the runs)", file=sys.stderr)
        return 1
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    runs = Runs(out / "runs", args.reuse)
    json_path = out / "fig4c.json"
    record = _with_int_k(json.loads(json_path.read_text())) \
        if json_path.is_file() and set(settings) != {"paper", "bundled"} else {}
    record.setdefault("settings", {})
    record.update(paper=PAPER_CLAIM, k_max=K_MAX, seed=args.seed,
                  motions={k: {"path": rel(v), "sha256": sha256(v)} for k, v in motions.items()},
                  setting_descriptions=SETTINGS, command=" ".join(["python", "scripts/fig4c_synergies.py",
                                                                  *(argv if argv is not None else sys.argv[1:])]))
    n_variants = N_VARIANTS if args.investigate else 0
    total = len(motions) * (len(settings) + n_variants)
    try:
        with tqdm(total=total, desc="fig4c replays", unit="replay", mininterval=1.0) as bar:
            for name in settings:
                record["settings"][name] = {"description": SETTINGS[name], **run_setting(
                    name, runs, motions, args.refit, args.paper_reserves if name == "paper" else None, args.seed,
                    progress=bar)}
                if name == "paper":
                    record["settings"][name]["reserves_uNmm"] = args.paper_reserves
            if args.investigate:
                record["investigation"] = investigate(runs, motions, args.paper_reserves, args.seed, bar)
    except FlycompileError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    order = [s for s in SETTINGS if s in record["settings"]]
    record["settings"] = {s: record["settings"][s] for s in order}
    atomic_write_text(json_path, json.dumps(record, indent=1, default=str) + "\n")
    text = tables(record)
    atomic_write_text(out / "fig4c.md", text)
    plot(record, out / "fig4c.png")
    print(text)
    print(f"written: {json_path}, {out / 'fig4c.png'}, {out / 'fig4c.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
