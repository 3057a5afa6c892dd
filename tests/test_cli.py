"""The command line: compile, validate, list, schema, import-osim, check; exit codes and messages."""

from __future__ import annotations

from pathlib import Path

import pytest

from flycompile.cli import main

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
PAPER = ROOT / "specs" / "drosophila" / "source" / "flymimic_best_combined.osim"


def test_compile_all_targets(tmp_path, capsys):
    assert main([str(TINY), "--target", "all", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "two_link.xml").is_file() and (tmp_path / "two_link.osim").is_file()
    assert "mjcf: wrote" in out and "osim: wrote" in out and "3 DoFs" in out


def test_compile_default_spec_is_the_bundled_foreleg(tmp_path, capsys):
    assert main(["--target", "osim", "-o", str(tmp_path)]) == 0
    assert "foreleg.yaml" in capsys.readouterr().out
    assert (tmp_path / "drosophila_foreleg.osim").is_file()
    assert len(list((tmp_path / "meshes").glob("*.stl"))) == 10


def test_validate_and_list(capsys):
    assert main(["validate", str(TINY)]) == 0
    assert "valid (4 bodies, 3 DoFs: hip_pitch, hip_roll, knee_pitch; 3 muscles)" in capsys.readouterr().out
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "mjcf" in out and "osim" in out and "experiments:" in out


def test_schema_check_passes_on_the_committed_schema(capsys):
    assert main(["schema", "--check"]) == 0


def test_schema_check_fails_when_stale(tmp_path, capsys):
    (tmp_path / "spec.schema.json").write_text("{}\n")
    assert main(["schema", "--check", "-o", str(tmp_path)]) == 1
    assert "stale" in capsys.readouterr().err
    assert main(["schema", "-o", str(tmp_path)]) == 0
    assert main(["schema", "--check", "-o", str(tmp_path)]) == 0


def test_import_osim_then_compile(tmp_path, capsys):
    spec = tmp_path / "fore.yaml"
    keep = "^(Thorax|LF(Coxa|Trochanter|Femur|Tibia|Tarsus[1-5]))$"
    assert main(["import-osim", str(PAPER), "-o", str(spec), "--keep", keep, "--units", "mm,g,s"]) == 0
    assert main(["validate", str(spec)]) == 0
    assert "7 DoFs" in capsys.readouterr().out


def test_import_osim_missing_file_is_a_clean_error(tmp_path, capsys):
    assert main(["import-osim", str(tmp_path / "none.osim"), "-o", str(tmp_path / "x.yaml")]) == 1
    err = capsys.readouterr().err
    assert "file not found" in err and "Traceback" not in err


def test_check_loads_compiled_mjcf(tmp_path, capsys):
    main([str(TINY), "--target", "mjcf", "-o", str(tmp_path)])
    capsys.readouterr()
    assert main(["check", str(tmp_path / "two_link.xml")]) == 0
    assert "MuJoCo" in capsys.readouterr().out


def test_unknown_experiment_lists_available(capsys):
    assert main(["run", "replya", str(TINY)]) == 1
    err = capsys.readouterr().err
    assert "Unknown experiment 'replya'" in err and "Available:" in err


def test_missing_target_is_a_usage_error():
    with pytest.raises(SystemExit) as e:
        main([str(TINY)])
    assert e.value.code == 2


def test_check_muscles_reports_every_muscle(capsys):
    assert main(["check-muscles", str(TINY)]) == 0
    out = capsys.readouterr().out
    for name in ("hip_flexor", "hip_extensor", "knee_flexor"):
        assert name in out
    assert "rms %" in out
