"""scripts/fig4c_synergies.py (issue 17, item 5): the three settings run by the experiments' own code, the refit merged
into an earlier record, runs reused only when nothing changed, bad arguments refused with exit 1."""

from __future__ import annotations

import importlib.util
import json
import sys

import numpy as np
import pytest
from _data import ROOT


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("fig4c_synergies", ROOT / "scripts" / "fig4c_synergies.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fig4c_synergies"] = mod
    spec.loader.exec_module(mod)
    return mod


def short_motion(src, dst, n):
    """The first n frames of a flycompile motion file (same format)."""
    d = np.load(src, allow_pickle=False)
    arrays = {k: (d[k][:n] if d[k].ndim and k in ("t", "q", "qd", "qdd", "mask") else d[k]) for k in d.files}
    np.savez(dst, **arrays)
    return dst


@pytest.fixture(scope="module")
def motions(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("motions")
    walk = short_motion(ROOT / "data" / "motions" / "walking.npz", tmp / "walking.npz", 40)
    groom = short_motion(ROOT / "data" / "motions" / "grooming_bout2.npz", tmp / "grooming_bout2.npz", 40)
    return walk, groom


def test_settings_side_by_side_and_the_refit_merged(script, motions, tmp_path, capsys):
    walk, groom = motions
    out = tmp_path / "fig4c"
    assert script.main(["--walking", str(walk), "--grooming", str(groom), "-o", str(out)]) == 0
    rec = json.loads((out / "fig4c.json").read_text())
    assert list(rec["settings"]) == ["paper", "bundled"]
    paper, bundled = rec["settings"]["paper"], rec["settings"]["bundled"]
    # the paper setting is the OpenSim peer of foreleg.yaml with OpenSim's SO and reserves: every frame feasible
    assert paper["spec"].endswith("foreleg.yaml") and paper["model"].endswith("_osim_peer")
    assert paper["replay_settings"]["passive_muscle_forces"] is False and paper["replay_settings"]["forward"] is False
    assert paper["replay_settings"]["reserves"] == script.PAPER_RESERVES
    assert all(n["so_infeasible"] == 0 for n in paper["so"].values())
    assert bundled["spec"].endswith("foreleg_fitted.yaml") and bundled["replay_settings"].get("reserves") is None
    for s in rec["settings"].values():
        assert set(s["behaviours"]) == {"walking", "grooming", "combined"}
        for b in s["behaviours"].values():
            v = [b["vaf"][str(k)] for k in range(1, 7)]
            assert all(0 <= x <= 1 for x in v) and v == sorted(v)
            assert b["k_needed_90"] == next((k for k in range(1, 7) if v[k - 1] >= 0.9), None)
    printed = capsys.readouterr().out
    assert "| paper | walking | 40 |" in printed and "| bundled | grooming |" in printed
    assert (out / "fig4c.png").stat().st_size > 0 and (out / "fig4c.md").read_text() in printed
    # setting c, the lead's command: merged into the record, the other settings kept; runs reused when unchanged
    stamp = (out / "runs" / "replay" / "paper_walking" / "summary.json").stat().st_mtime_ns
    refit = ROOT / "specs" / "drosophila" / "foreleg_fitted.yaml"
    assert script.main(["--settings", "refit", "--refit", str(refit), "--reuse", "--walking", str(walk),
                        "--grooming", str(groom), "-o", str(out)]) == 0
    rec2 = json.loads((out / "fig4c.json").read_text())
    assert list(rec2["settings"]) == ["paper", "bundled", "refit"]
    assert rec2["settings"]["paper"] == rec["settings"]["paper"]
    # the merged table and plot read the earlier settings' VAF too (read back from JSON, keys are strings there)
    md = (out / "fig4c.md").read_text()
    paper_row = next(r for r in md.splitlines() if r.startswith("| paper | walking |"))
    assert "–" not in paper_row
    assert f"{100 * paper['behaviours']['walking']['vaf']['1']:.1f}" in paper_row
    # the same spec as 'bundled', the same settings: the same activations, so the same VAF
    for label, b in rec2["settings"]["refit"]["behaviours"].items():
        assert b["vaf"] == pytest.approx(bundled["behaviours"][label]["vaf"], abs=1e-9)
    assert script.main(["--settings", "paper", "--reuse", "--walking", str(walk), "--grooming", str(groom), "-o",
                        str(out)]) == 0
    assert (out / "runs" / "replay" / "paper_walking" / "summary.json").stat().st_mtime_ns == stamp


def test_bad_arguments_exit_1(script, motions, tmp_path, capsys):
    walk, groom = motions
    assert script.main(["--settings", "refit", "--walking", str(walk), "--grooming", str(groom), "-o",
                        str(tmp_path / "o")]) == 1
    assert "needs --refit" in capsys.readouterr().err
    assert script.main(["--walking", str(tmp_path / "nope.npz"), "-o", str(tmp_path / "o")]) == 1
    assert "nope.npz" in capsys.readouterr().err
    assert script.main(["--paper-reserves", "0", "--walking", str(walk), "--grooming", str(groom), "-o",
                        str(tmp_path / "o")]) == 1


def test_the_investigation_changes_one_choice_at_a_time(script, motions, tmp_path):
    walk, groom = motions
    out = tmp_path / "inv"
    assert script.main(["--investigate", "--walking", str(walk), "--grooming", str(groom), "-o", str(out)]) == 0
    inv = json.loads((out / "fig4c.json").read_text())["investigation"]
    assert len(inv) == script.N_VARIANTS and inv[0]["choice"] == "reference"
    rows = {r["change"]: r for r in inv}
    ref = inv[0]
    # each row is its own computation: the choices that change the activations or the measure change the VAF
    for change, r in rows.items():
        if r is ref:
            continue
        if r["choice"] == "frames":  # a subset of the frames (all of them where every frame is good or moving)
            for label, b in r["behaviours"].items():
                assert b["frames"] <= ref["behaviours"][label]["frames"], change
            continue
        assert r["behaviours"] != ref["behaviours"] or r["so"] != ref["so"], change
    # without reserves SO is infeasible on some frames of these short motions, and excluding them drops frames
    no_res = next(r for c, r in rows.items() if c.startswith("no reserves; SO-infeasible frames excluded"))
    kept = next(r for c, r in rows.items() if c.startswith("no reserves; SO-infeasible frames kept"))
    assert no_res["reserves_uNmm"] is None
    assert no_res["behaviours"]["walking"]["frames"] <= kept["behaviours"]["walking"]["frames"] == 40
    bouts = next(r for c, r in rows.items() if c.startswith("each grooming bout alone"))
    assert set(bouts["behaviours"]) == {"walking", "grooming_bout2"}
    centred = next(r for c, r in rows.items() if c.startswith("centred (R²"))
    assert centred["behaviours"]["walking"]["vaf"]["1"] < ref["behaviours"]["walking"]["vaf"]["1"]
    assert "## The paper setting with one choice changed" in (out / "fig4c.md").read_text()
