"""The HTML report: self-contained, one plot per section, the 3-D animation's frames, and (where
the system's Chromium exists) a real headless browser that renders it without console errors."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import quadsmc
from quadsmc.report import ReportError, build, write_report

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    sc = quadsmc.load_scenario("paper", ["simulation.duration=2", "metrics.settle_time=0.5"])
    result = quadsmc.simulate(sc)
    quadsmc.write_results(result, root / "flight")
    r = subprocess.run([sys.executable, "-m", "quadsmc", "montecarlo", "paper", "--runs", "4",
                        "--set", "simulation.duration=1", "--set", "metrics.settle_time=0.2",
                        "--vary", "vehicle.m=uniform(0.45,0.6)", "--out", str(root / "mc")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return root, result


def test_flight_report_is_self_contained_with_its_plots(folders):
    root, result = folders
    page = build(root / "flight")
    assert "<script src=" not in page and "<link " not in page  # nothing fetched to view it
    assert page.count("Plotly.newPlot(") == 5 and "position_rmse_m" in page
    # the vehicle is animated at 120 instants along the 2-s flight (2000 steps)
    assert len(re.findall(r'"name":"\d+\.\d\d"', page)) >= 100
    path = write_report(root / "flight")
    assert path == root / "flight" / "report.html" and path.stat().st_size > 4_000_000
    assert [p.name for p in (root / "flight").iterdir() if p.name.startswith(".")] == [".quadsmc"]
    with pytest.raises(ReportError, match="neither a flight"):
        build(root)


def test_report_reads_any_time_series_format_the_same(folders, tmp_path):
    root, result = folders
    from quadsmc.report import _series

    ref = _series(root / "flight")
    for fmt in ("csv", "mat", "parquet"):
        quadsmc.write_results(result, tmp_path / fmt, formats=(fmt,))
        got = _series(tmp_path / fmt)
        for k in ("t", "X", "reference", "U", "U_cmd", "rotor_speeds", "X_hat", "P_diag"):
            np.testing.assert_array_equal(np.asarray(got[k], float), ref[k].astype(float),
                                          err_msg=f"{fmt} {k}")


def test_animation_writes_a_gif_of_the_flight(folders, tmp_path):
    from PIL import Image

    from quadsmc.plots.animation import write_animation

    _, result = folders
    path = write_animation(result, tmp_path / "f.gif", frames=12)
    with Image.open(path) as im:
        assert im.n_frames == 12
    with pytest.raises(ValueError, match=".gif or .mp4"):
        write_animation(result, tmp_path / "f.avi")


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="no system Chromium (.ci/run installs Debian's)")
def test_report_renders_in_a_headless_browser(folders, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    root, _ = folders
    pages = [write_report(root / "flight"), write_report(root / "mc")]
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM,
                                    args=["--no-sandbox", "--use-gl=swiftshader",
                                          "--enable-unsafe-swiftshader"])
        try:
            for page_path in pages:
                page = browser.new_page(viewport={"width": 1300, "height": 900})
                errors: list[str] = []
                page.on("console", lambda m, e=errors: e.append(m.text) if m.type == "error" else None)
                page.on("pageerror", lambda exc, e=errors: e.append(str(exc)))
                page.goto(Path(page_path).as_uri())
                page.wait_for_function(
                    "[...document.querySelectorAll('.js-plotly-plot')].length > 0 && "
                    "[...document.querySelectorAll('.js-plotly-plot')].every(d => d._fullLayout)",
                    timeout=90_000)
                traces = page.evaluate(
                    "[...document.querySelectorAll('.js-plotly-plot')].map(d => d.data.length)")
                drawn = page.evaluate("document.querySelectorAll('.main-svg .trace').length")
                assert errors == [], errors
                assert traces and min(traces) >= 1 and drawn >= len(traces)
                if page_path.parent.name == "flight":
                    assert len(traces) == 5
                    assert page.evaluate("document.querySelectorAll('canvas').length") >= 1  # 3-D
                shot = tmp_path / f"{page_path.parent.name}.png"
                page.screenshot(path=str(shot))
                assert shot.stat().st_size > 20_000
                if os.environ.get("QUADSMC_SCREENSHOT_DIR"):  # to look at it
                    shutil.copy(shot, Path(os.environ["QUADSMC_SCREENSHOT_DIR"]) / shot.name)
                page.close()
        finally:
            browser.close()


def test_report_command_line(folders, tmp_path):
    root, _ = folders
    r = subprocess.run([sys.executable, "-m", "quadsmc", "report", str(root / "mc"), "--out",
                        str(tmp_path / "mc.html")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "mc.html").stat().st_size > 4_000_000
    for args, msg in ((["report", str(tmp_path)], "neither a flight"),
                      (["report", str(root / "mc"), "--out", str(tmp_path / "x.txt")], ".html")):
        r = subprocess.run([sys.executable, "-m", "quadsmc", *args], capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1
