"""Tests of flycompile.results.report: one self-contained HTML page of a results folder, written at the end of every run."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
from pydantic import Field

from flycompile.errors import FlycompileError
from flycompile.experiments.base import Experiment, ExperimentConfig
from flycompile.results.report import build_report, flatten, write_report


def png_bytes(seed: int) -> bytes:
    import io

    from PIL import Image

    rng = np.random.default_rng(seed)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 255, (12, 16, 3), dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def mp4(path: Path, n: int = 3) -> Path:
    import imageio_ffmpeg

    gen = imageio_ffmpeg.write_frames(str(path), (32, 32), fps=10, macro_block_size=2, ffmpeg_log_level="error")
    gen.send(None)
    for k in range(n):
        gen.send(np.full((32, 32, 3), 40 * k, dtype=np.uint8))
    gen.close()
    return path


@pytest.fixture()
def folder(tmp_path):
    d = tmp_path / "results"
    d.mkdir()
    rec = {"experiment": "demo", "model": "two_link", "spec": "/x/two_link.yaml", "seed": 3,
           "config": {"alpha": 0.5, "mode": "fast <b>", "nested": {"k": [1, 2]}},
           "seconds": 1.25, "flycompile": "0.1.0", "python": "3.11.7",
           "results": {"rmse_deg": {"hip": 1.2345678, "knee": 0.5}, "long": list(range(100)), "ok": True}}
    (d / "summary.json").write_text(json.dumps(rec))
    (d / "angles.png").write_bytes(png_bytes(1))
    (d / "sub").mkdir()
    (d / "sub" / "trace.png").write_bytes(png_bytes(2))
    (d / "data.csv").write_text("a,b\n1,2\n")
    mp4(d / "run.mp4")
    (d / "checkpoints").mkdir()
    (d / "checkpoints" / "latest.zip").write_bytes(b"x")  # training state: not in a report
    return d


def embedded(html: str, kind: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(rf"data:{kind};base64,([A-Za-z0-9+/=]+)", html)]


def test_report_embeds_plots_video_numbers_and_provenance(folder):
    p = write_report(folder)
    assert p == folder / "report.html"
    html = p.read_text()
    assert html.startswith("<!DOCTYPE html>") and "<title>demo — two_link</title>" in html
    # every PNG, byte for byte; the video too
    pngs = embedded(html, "image/png")
    assert sorted(pngs) == sorted([(folder / "angles.png").read_bytes(), (folder / "sub" / "trace.png").read_bytes()])
    assert embedded(html, "video/mp4") == [(folder / "run.mp4").read_bytes()]
    # provenance, config (escaped) and the summary numbers
    for text in ("/x/two_link.yaml", "3.11.7", "rmse_deg.hip", "1.23457", "nested.k", "[1, 2]", "mode",
                 "fast &lt;b&gt;", "[100 values"):
        assert text in html, text
    assert "<b>" not in html
    # data files listed with relative links; training state left out; nothing fetched from the web
    assert 'href="data.csv"' in html and 'href="sub/trace.png"' in html and "latest.zip" not in html
    assert not re.search(r'(src|href)="(https?:)?//', html)


def test_large_videos_are_linked_not_embedded(folder, tmp_path):
    out = tmp_path / "elsewhere" / "page.html"
    write_report(folder, out, embed_video_mb=0)
    html = out.read_text()
    assert not embedded(html, "video/mp4")
    assert 'src="../results/run.mp4"' in html  # relative to where the page is


def test_report_is_deterministic(folder):
    assert build_report(folder) == build_report(folder)


def test_report_errors(tmp_path, capsys):
    from flycompile.cli import main

    with pytest.raises(FlycompileError, match="no summary.json"):
        build_report(tmp_path)
    (tmp_path / "summary.json").write_text("{not json")
    with pytest.raises(FlycompileError, match="not valid JSON"):
        build_report(tmp_path)
    assert main(["report", str(tmp_path / "missing")]) == 1
    assert "no such folder" in capsys.readouterr().err


def test_cli_report(folder, capsys):
    from flycompile.cli import main

    assert main(["report", str(folder)]) == 0
    assert (folder / "report.html").is_file() and "report.html" in capsys.readouterr().out


def test_flatten():
    rows = dict(flatten({"a": {"b": 1.0, "c": [1, 2, 3]}, "d": [{"e": None}], "f": list(range(20))}))
    assert rows["a.b"] == "1" and rows["a.c"] == "[1, 2, 3]" and rows["d[0].e"] == "null"
    assert rows["f"].startswith("[20 values") and "max 19" in rows["f"]


class _DemoConfig(ExperimentConfig):
    n: int = Field(default=2)


class _Demo(Experiment):
    name = "demo"
    Config = _DemoConfig

    def _run(self, model, config, rng, outdir):
        (outdir / "plot.png").write_bytes(png_bytes(config.n))
        return {"n": config.n}


class _M:
    name = "m"
    source = ""


def test_every_run_writes_its_report_unless_told_not_to(tmp_path):
    r = _Demo().run(_M(), config={"n": 4}, outdir=tmp_path / "a")
    html = (tmp_path / "a" / "report.html").read_text()
    assert embedded(html, "image/png") == [(tmp_path / "a" / "plot.png").read_bytes()]
    assert tmp_path / "a" / "report.html" in r.files
    # the setting does not enter the experiment's recorded config
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["config"] == {"n": 4}
    _Demo().run(_M(), config={"n": 4, "report": False}, outdir=tmp_path / "b")
    assert not (tmp_path / "b" / "report.html").exists() and (tmp_path / "b" / "summary.json").is_file()
    with pytest.raises(FlycompileError, match="setting 'report': must be true or false"):
        _Demo().run(_M(), config={"report": "maybe"}, outdir=tmp_path / "c")
    with pytest.raises(FlycompileError, match="Valid settings: n, report"):
        _Demo().run(_M(), config={"m": 1}, outdir=tmp_path / "c")
