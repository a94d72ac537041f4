"""`allocator report`: the page's numbers are the study's, and it works in a real browser.

The browser tests drive Debian's Chromium headless through Selenium and its chromedriver
(`.ci/run` installs them where missing); they skip, saying why, only where neither exists.
"""

from __future__ import annotations

import io
import json
import shutil
import time

import numpy as np
import pytest

from allocator import load_scenario, run_study
from allocator.arms.states import load_arms
from allocator.cli import main
from allocator.methods.registry import series
from allocator.polytope.team import team_polytope
from allocator.report.draw import worst_instant
from allocator.report.page import FILE, limiting, report_figures, slider_indices

from .problems import PAPER

RATE = 10.0  # [Hz] 101 samples of the paper's two cycles


@pytest.fixture(scope="module")
def study():
    sc = load_scenario(PAPER)
    result = run_study(sc, RATE)
    names = tuple(a.joint_names for a in load_arms(sc))
    return sc, result, report_figures(sc, result, result.samples, names, frames=12)


def _traces(fig, **meta):
    return [t for t in fig.data if t.meta and all(t.meta.get(k) == v for k, v in meta.items())]


def test_certified_and_claimed_stretches_make_up_each_method(study):
    sc, result, figs = study
    for m in ("K0", "K1", "lambda_opt", "K_beta_consistent"):
        (cert,), (claim,) = _traces(figs["capability"], method=m, part="certified"), \
            _traces(figs["capability"], method=m, part="claimed")
        v = result.columns[m]
        ok = result.columns[f"certified_{m}"] > 0.5
        y_c = np.array([np.nan if y is None else y for y in cert.y])
        y_d = np.array([np.nan if y is None else y for y in claim.y])
        np.testing.assert_array_equal(np.isfinite(y_c), ok & np.isfinite(v))
        np.testing.assert_array_equal(np.where(ok, y_c, y_d), v)
    assert not np.any(result.columns["certified_K0"])  # the paper's K0: claims only


def test_utilisation_and_the_tightest_joint_are_the_certificates(study):
    sc, result, figs = study
    certs = series(result.samples, ["lambda_opt", "K1"])
    for m in ("lambda_opt", "K1"):
        arms = _traces(figs["utilisation"], method=m)
        got = np.array([[np.nan if y is None else y for y in t.y] for t in arms]).T
        np.testing.assert_allclose(got, certs[m].utilisation, rtol=1e-12)
        lim = limiting(result.samples, certs[m].wrenches)
        np.testing.assert_array_equal(lim.arm, np.argmax(certs[m].utilisation, axis=1))
        (trace,) = _traces(figs["capability"], method=m, part="certified")
        names = result.samples.arm_names
        assert [row[0] for row in trace.customdata] == [names[a] for a in lim.arm]


def test_the_slider_holds_the_team_at_its_instants(study):
    sc, result, figs = study
    team = figs["team"]
    samples = result.samples
    picks = slider_indices(samples, 12)
    assert worst_instant(samples) in picks and len(team.frames) == len(picks)
    arms = load_arms(sc)
    for frame, k in zip(team.frames, picks, strict=True):
        assert float(frame.name) == pytest.approx(samples.t[k], abs=1e-4)
        for i, arm in enumerate(arms):  # trace i: arm i's base, joints and grasp
            sk = arm.joint_positions_in_world(samples.q[i][k])
            np.testing.assert_allclose(frame.data[i].x, sk[:, 0], atol=1e-12)
            np.testing.assert_allclose(frame.data[i].y, sk[:, 2], atol=1e-12)
    step = team.layout.sliders[0].active
    assert float(team.layout.sliders[0].steps[step].label) == pytest.approx(
        samples.t[worst_instant(samples)], abs=1e-3)


def test_the_polytope_ray_leaves_at_lambda_star(study):
    sc, result, figs = study
    k = worst_instant(result.samples)
    ray = figs["polytope"].data[1]
    exit_point = np.array([ray.x[1], ray.y[1], ray.z[1]])
    lam = result.columns["lambda_opt"][k]
    np.testing.assert_allclose(exit_point, lam * result.samples.wrench_object[k], rtol=1e-6)
    assert team_polytope(result.samples[k]).exit_scale == pytest.approx(lam, rel=1e-6)


def test_report_writes_the_page_and_refuses_a_page_too_long(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", str(PAPER), "--rate", "5", "--metrics", "K0,K1,lambda_opt",
                 "--out", str(out)]) == 0
    text = (out / FILE).read_text(encoding="utf-8")
    assert "Plotly" in text and 'id="capability"' in text and 'id="team"' in text
    assert "report.html" in capsys.readouterr().out
    bad = tmp_path / "bad"
    assert main(["report", str(PAPER), "--rate", "2000", "--out", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("allocator: error:") and "--rate" in err
    assert not bad.exists()
    assert main(["study", str(PAPER), "--rate", "5", "--metrics", "lambda_opt", "--html",
                 "--out", str(tmp_path / "s")]) == 0
    assert (tmp_path / "s" / FILE).is_file()


# --- in a real browser ------------------------------------------------------------------------

def _driver():
    webdriver = pytest.importorskip("selenium.webdriver")
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver_path = shutil.which("chromedriver")
    if browser is None or driver_path is None:
        pytest.skip("no Chromium and chromedriver on this machine (apt-get install chromium "
                    "chromium-driver)")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = browser
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--window-size=1300,1000"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(driver_path), options=opts)


@pytest.fixture(scope="module", params=["paper_omx4", "dual_panda_box"])
def page(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param)
    scenario = PAPER.parent / f"{request.param}.toml"
    assert main(["report", str(scenario), "--rate", "10", "--out", str(out)]) == 0
    driver = _driver()
    try:
        driver.get((out / FILE).as_uri())
        _wait(driver, "return document.querySelectorAll('.js-plotly-plot .main-svg').length"
                      " >= 4 && window.Plotly !== undefined")
        driver.spatial = request.param == "dual_panda_box"
        driver.opening = float(json.loads((out / "summary.json").read_text())["metrics"]["K1"]
                               ["t_at_min"])
        yield driver
    finally:
        driver.quit()


def _wait(driver, script, timeout=30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if driver.execute_script(script):
            return
        time.sleep(0.1)
    raise AssertionError(f"the page never met: {script}")


def test_the_page_loads_without_a_console_error(page):
    errors = [e for e in page.get_log("browser") if e["level"] == "SEVERE"]
    assert errors == []
    ids = page.execute_script("return [...document.querySelectorAll('.js-plotly-plot')]"
                              ".map(d => d.id)")
    assert set(ids) == {"capability", "utilisation", "team", "polytope"}


def test_the_plots_are_drawn(page):
    from matplotlib.image import imread

    for id_ in ("capability", "team", "polytope"):
        el = page.find_element("id", id_)
        page.execute_script("arguments[0].scrollIntoView()", el)
        img = imread(io.BytesIO(el.screenshot_as_png))[..., :3]
        ink = np.mean(np.any(np.abs(img - img[0, 0]) > 0.1, axis=-1))  # off the background
        assert ink > 0.05, id_
        assert len(np.unique(img.reshape(-1, 3).round(2), axis=0)) > 20, id_  # not one colour
    n = page.execute_script("return document.getElementById('capability').data.length")
    assert n >= 16  # two traces (certified, claimed) a method


def test_the_team_is_drawn_in_its_space(page):
    team = page.execute_script("const g = document.getElementById('team');"
                               "return [g._fullData[0].type, !!g._fullLayout.scene]")
    assert team == (["scatter3d", True] if page.spatial else ["scatter", False])
    if page.spatial:  # a WebGL canvas holds the 3-D view
        assert page.execute_script("return document.querySelector('#team canvas') !== null")


def test_the_slider_opens_at_k1s_worst_instant_and_stays(page):
    read = ("const g = document.getElementById('team');"
            "return [g._fullLayout.sliders[0].active, "
            "document.getElementById('instant').textContent];")
    first = page.execute_script(read)
    time.sleep(1.5)  # nothing plays by itself
    assert page.execute_script(read) == first
    assert float(first[1]) == pytest.approx(page.opening, abs=1e-3)


def test_the_slider_moves_the_drawn_pose(page):
    from selenium.webdriver.common.action_chains import ActionChains

    read = ("const d = document.getElementById('team');"
            "return [Array.from(d._fullData[0].x), document.getElementById('instant').textContent,"
            " document.getElementById('capability').layout.shapes"
            ".find(s => s.name === 'instant').x0];")
    before = page.execute_script(read)
    rail = page.find_element("css selector", "#team .slider-rail-rect")
    page.execute_script("arguments[0].scrollIntoView({block: 'center'})", rail)
    width = rail.size["width"]
    at = page.execute_script("const s = document.getElementById('team')._fullLayout.sliders[0];"
                             "return s.active / (s.steps.length - 1);")
    target = 0.1 if at > 0.5 else 0.9  # of the rail, away from the grip (from its centre:)
    ActionChains(page).move_to_element_with_offset(rail, int((target - 0.5) * width),
                                                   0).click().perform()
    _wait(page, f"return document.getElementById('instant').textContent !== '{before[1]}'")
    after = page.execute_script(read)
    assert after[1] != before[1]
    assert not np.allclose(after[0], before[0])  # arm1's joints moved
    assert after[2] == pytest.approx(float(after[1]), abs=1e-3)  # and the instant's line


# --- a sweep's atlas ----------------------------------------------------------------------

SWEEP = PAPER.parent / "paper_omx4_payload.sweep.toml"


@pytest.fixture(scope="module")
def atlas(tmp_path_factory):
    out = tmp_path_factory.mktemp("atlas")
    assert main(["sweep", str(SWEEP), "--workers", "0", "--html", "--out", str(out)]) == 0
    return out


def test_the_atlas_cells_are_the_sweep_table(atlas):
    from allocator.sweep import load_sweep
    from allocator.sweep.outputs import read_table
    from allocator.sweep.page import atlas_figure

    spec = load_sweep(SWEEP)
    table = read_table(atlas / "sweep.parquet").to_pydict()
    heat = atlas_figure(spec, table).data[0]
    mass, limit = spec.axes[0].key, spec.axes[1].key
    for k, (m, tl, v) in enumerate(zip(table[mass], table[limit], table["lambda_opt_min"],
                                       strict=True)):
        i, j = list(heat.y).index(f"{tl:g}"), list(heat.x).index(f"{m:g}")
        assert heat.z[i][j] == pytest.approx(v, rel=1e-12)
        assert heat.customdata[i][j] == k


def test_a_click_on_the_atlas_opens_that_points_numbers(atlas):
    from selenium.webdriver.common.action_chains import ActionChains

    driver = _driver()
    try:
        driver.get((atlas / "atlas.html").as_uri())
        _wait(driver, "return document.querySelector('#atlas .nsewdrag') !== null")
        assert [e for e in driver.get_log("browser") if e["level"] == "SEVERE"] == []
        drag = driver.find_element("css selector", "#atlas .nsewdrag")
        w, h = drag.size["width"], drag.size["height"]
        # the cell of the first mass (left column) and the largest limit (top row)
        ActionChains(driver).move_to_element_with_offset(drag, int(-0.375 * w),
                                                         int(-0.375 * h)).click().perform()
        _wait(driver, "return document.querySelector('#point table') !== null")
        rows = driver.execute_script(
            "return [...document.querySelectorAll('#point tr')].map(r => "
            "[r.cells[0].textContent, r.cells[1].textContent])")
    finally:
        driver.quit()
    got = dict(rows)
    assert float(got["object.mass"]) == 1.0 and float(got["arms.*.torque_limit"]) == 1.4
    from allocator.sweep.outputs import read_table

    table = read_table(atlas / "sweep.parquet").to_pydict()
    k = table["point"].index(got["point"])  # the point's id
    assert float(got["lambda_opt_min"]) == pytest.approx(table["lambda_opt_min"][k])
