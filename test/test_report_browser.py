"""The replay report in a real browser: headless Chromium (Debian's ``chromium`` and
``chromium-driver``, installed by ``.ci/install-browser``) driven by Selenium opens
``report.html`` from disk; the page loads without console errors, every figure renders, and
every number that names its summary.json key equals summary.json.

Without the browser the tests fail, saying what is missing (they are not skipped)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from beam_comfort_ros.cli import report
from beam_comfort_ros.cli.main import main

MISSING = ("the browser test needs Debian's chromium and chromium-driver: run "
           "`sh .ci/install-browser` as root (make test does), or apt-get install -y chromium "
           "chromium-driver; missing: {}")


def _browser_paths() -> tuple[str, str]:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    missing = [n for n, p in (("chromium", chromium), ("chromedriver", driver)) if p is None]
    if missing:
        pytest.fail(MISSING.format(", ".join(missing)), pytrace=False)
    return str(chromium), str(driver)


@pytest.fixture(scope="module")
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chromium, driver = _browser_paths()
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,2000", "--disable-extensions", "--no-first-run"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(executable_path=driver), options=options)
    try:
        yield drv
    finally:
        drv.quit()


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("browser")
    assert main(["synth", str(tmp / "bag"), "--seconds", "24", "--rate-hz", "200",
                 "--seed", "6"]) == 0
    sets = ["--set", "estimation.window_s=12", "--set", "estimation.segment_s=2"]
    assert main(["replay", str(tmp / "bag"), "--out", str(tmp / "base"), *sets]) == 0
    assert main(["replay", str(tmp / "bag"), "--out", str(tmp / "whatif"), *sets,
                 "--set", "structure.first_bending_frequency_hz=10",
                 "--baseline", str(tmp / "base")]) == 0
    # a run with car-body accelerometers, as their summary.json will hold them
    carbody = tmp / "carbody"
    carbody.mkdir()
    doc = json.loads((tmp / "base" / "summary.json").read_text())
    doc["parameters"]["car_body.positions_m"] = [0.5, 6.5]
    doc["final"]["comfort_index_measured"] = [4.0, 2.2]
    (carbody / "summary.json").write_text(json.dumps(doc))
    report.write_report(carbody)
    return {"base": tmp / "base", "whatif": tmp / "whatif", "carbody": carbody}


def _lookup(doc: dict, key: str):
    node = doc
    # keys are dotted paths; parameter names hold dots themselves
    if key.startswith("parameters."):
        rest = key[len("parameters."):]
        name, _, index = rest.rpartition(".")
        return doc["parameters"][name][int(index)] if index.isdigit() else \
            doc["parameters"][rest]
    for part in key.split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


@pytest.mark.parametrize("name", ["base", "whatif", "carbody"])
def test_page_in_chromium(browser, pages, name: str) -> None:
    run = pages[name]
    summary = json.loads((run / "summary.json").read_text())
    browser.get((run / "report.html").resolve().as_uri())
    assert browser.execute_script("return document.readyState") == "complete"
    errors = [entry for entry in browser.get_log("browser") if entry["level"] == "SEVERE"]
    assert errors == [], errors
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth,"
        " i.naturalHeight, i.getBoundingClientRect().width])")
    expected = {"base": 4, "whatif": 4, "carbody": 5}[name]
    assert len(images) == expected, images
    for alt, complete, width, height, shown in images:
        assert complete and width > 0 and height > 0 and shown > 0, alt
    cells = browser.execute_script(
        "return Array.from(document.querySelectorAll('[data-key]')).map("
        "e => [e.dataset.key, e.dataset.value === undefined ? null : e.dataset.value,"
        " e.textContent.trim()])")
    keys = {k for k, _, _ in cells}
    assert {"final.a_v_m_rad", "final.a_v_ci95.0", "final.a_v_ci95.1",
            "final.comfort_index.0", "bag.duration_s", "distance_km"} <= keys
    checked = 0
    for key, value, text in cells:
        if key == "distance_km":
            assert text == f"{report.distances_m(summary)[-1] / 1e3:.3f}"
            continue
        expected_value = _lookup(summary, key)
        if value is None:  # a plain span: the text only
            assert text == f"{float(expected_value):.{1 if 'duration' in key else 2}f}", key
            continue
        if expected_value is None:
            assert value == "null" and text == "n/a", key
            continue
        assert float(value) == float(expected_value), key  # the exact number
        spec = ".4g" if "a_v" in key else ".3f"
        assert text == format(float(expected_value), spec), key  # as shown
        checked += 1
    n_positions = len(summary["positions_m"])
    assert checked >= 3 + 3 * n_positions
    if name == "carbody":
        assert browser.find_element("id", "car-body").is_displayed()
    else:
        assert "No car-body accelerometers" in browser.find_element(
            "id", "car-body-none").text
    if name == "whatif":
        assert "structure.first_bending_frequency_hz=10 (baseline 8)" in \
            browser.find_element("id", "baseline").text
    assert not math.isnan(float(summary["final"]["a_v_m_rad"]))
