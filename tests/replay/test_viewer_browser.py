"""The viewer in a real headless Chromium (Debian's ``chromium`` driven by Selenium and ``chromedriver``).

It opens a generated viewer, checks that the page logs no console error, moves the time slider and
compares what the page shows (energized share, crew statuses, damage counts) with
``Replay.state_at`` (what ``marl-restore replay FILE --at t`` prints), clicks a decision and
compares the probabilities shown with the record's, and saves a screenshot under pytest's
temporary folder (``--basetemp`` to keep it). The values are read from element ids and ``data-*``
attributes, never from pixels.

Without Chromium the test is skipped, except in CI (``CI`` set), where ``.ci/run`` installs it
and a missing browser is a failure.
"""

import os
import tempfile
from pathlib import Path

import pytest

from marl_restore.replay import load_replay
from marl_restore.replay.viewer import write_viewer
from marl_restore.replay.viewer_data import US_PER_H

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--window-size=1400,1000")


def _unavailable(message: str):
    if os.environ.get("CI"):
        pytest.fail(f"{message} (CI must run the browser test: .ci/run installs chromium and chromium-driver)")
    pytest.skip(message)


@pytest.fixture(scope="module")
def browser():
    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        _unavailable("headless Chromium is not installed (apt-get install -y chromium chromium-driver)")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        _unavailable("selenium is not installed (pip install -e '.[test]')")
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for flag in FLAGS:
        opts.add_argument(flag)
    profile = tempfile.TemporaryDirectory(prefix="marl-restore-chromium-")
    opts.add_argument(f"--user-data-dir={profile.name}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()
        profile.cleanup()


def open_viewer(driver, html: Path) -> None:
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(html.resolve().as_uri())
    try:
        WebDriverWait(driver, 15).until(lambda d: d.execute_script("return document.documentElement.dataset.ready"))
    except TimeoutException:
        pytest.fail(f"the viewer did not finish its first draw in 15 s; browser log: {driver.get_log('browser')}")


def move_slider(driver, t_h: float) -> int:
    t_us = round(t_h * US_PER_H)
    driver.execute_script("const s = document.getElementById('time-slider'); s.value = arguments[0];"
                          "s.dispatchEvent(new Event('input', {bubbles: true}));", str(t_us))
    return t_us


def by_id(driver, element_id: str):
    from selenium.webdriver.common.by import By

    return driver.find_element(By.ID, element_id)


def shown(driver, pane: str = "p0") -> dict:
    from selenium.webdriver.common.by import By

    en = by_id(driver, f"{pane}-energized")
    dm = by_id(driver, f"{pane}-damage")
    return {"share": float(en.get_attribute("data-share")), "text": en.text,
            "crews": {tr.get_attribute("data-crew"): tr.get_attribute("data-status")
                      for tr in driver.find_elements(By.CSS_SELECTOR, f"#{pane}-crews tr[data-crew]")},
            "counts": tuple(int(dm.get_attribute(f"data-{k}")) for k in ("known", "unknown", "repaired"))}


def assert_matches_replay_at(driver, rep, t_h: float, pane: str = "p0") -> None:
    ref = rep.state_at(t_h)
    got = shown(driver, pane)
    assert got["share"] == pytest.approx(ref["energized_share"], abs=1e-6), t_h
    assert got["text"] == f"{100 * ref['energized_share']:.1f} %"  # as `replay --at` prints it
    assert got["crews"] == ref["crews"], t_h
    assert got["counts"] == (len(ref["known_unrepaired"]), len(ref["unknown_unrepaired"]), len(ref["repaired"]))


def click(driver, element) -> None:
    """Scroll the element to the middle of the window (clear of the sticky header), then click it."""
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", element)
    element.click()


def severe_logs(driver) -> list:
    return [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def test_viewer_in_headless_chromium(browser, explained_replay, tmp_path):
    from selenium.webdriver.common.by import By

    rep = load_replay(explained_replay)
    html = write_viewer([explained_replay], tmp_path / "viewer.html")
    open_viewer(browser, html)
    assert severe_logs(browser) == []

    d = rep.decisions
    busy = d[d["kind"] == "repair"]["t_h"]
    times = [float(busy.iloc[len(busy) // 2]), round(float(busy.iloc[len(busy) // 2]) + 0.3217, 6), 0.0,
             float(rep.summary["hours"])]
    for t in times:
        t_us = move_slider(browser, t)
        assert by_id(browser, "time-label").get_attribute("data-t-us") == str(t_us)
        assert_matches_replay_at(browser, rep, t)
    statuses = set(rep.state_at(times[0])["crews"].values()) | set(rep.state_at(times[1])["crews"].values())
    assert len(statuses) >= 2  # the chosen times show crews doing different things

    # a decision: click it in the list, its record shows the recorded probabilities
    move_slider(browser, times[0])
    rows = browser.find_elements(By.CSS_SELECTOR, "#p0-declist tr[data-index]")
    assert rows
    row = rows[len(rows) // 2]
    i = int(row.get_attribute("data-index"))
    click(browser, row)
    record = d.iloc[i]
    box = by_id(browser, "p0-record")
    assert box.get_attribute("data-index") == str(i) and box.get_attribute("data-crew") == record["crew"]
    assert by_id(browser, "p0-rec-chosen").text == record["meaning"]
    assert by_id(browser, "p0-rec-feasible").text == str(record["n_feasible"])
    assert float(by_id(browser, "p0-rec-value").get_attribute("data-value")) == pytest.approx(record["value"], abs=1e-4)
    top = browser.find_elements(By.CSS_SELECTOR, "#p0-rec-topk tr[data-prob]")
    assert len(top) == len(record["top_k"]) >= 2
    for tr, (action, prob, meaning) in zip(top, record["top_k"]):
        assert int(tr.get_attribute("data-action")) == action
        assert float(tr.get_attribute("data-prob")) == pytest.approx(prob, abs=1e-6)
        assert float(tr.find_element(By.CSS_SELECTOR, "td.p").text) == pytest.approx(prob, abs=5e-4)
        assert meaning in tr.text
    # the click moved the time to that decision, and the state still matches
    t_dec = float(record["t_h"])
    assert by_id(browser, "time-label").get_attribute("data-t-us") == str(round(t_dec * US_PER_H))
    assert_matches_replay_at(browser, rep, t_dec)

    # step to the next decision, select a crew, play a little
    click(browser, by_id(browser, "next-decision"))
    later = d[d["t_h"] > t_dec]["t_h"].min()
    assert by_id(browser, "time-label").get_attribute("data-t-us") == str(round(later * US_PER_H))
    click(browser, by_id(browser, "p0-crew-1"))
    assert by_id(browser, "p0-record").get_attribute("data-crew") in ("crew_1", None)
    assert "sel" in by_id(browser, "p0-crew-1").get_attribute("class")
    click(browser, by_id(browser, "play"))
    browser.execute_script("return new Promise(r => setTimeout(r, 300))")
    click(browser, by_id(browser, "play"))
    assert int(by_id(browser, "time-label").get_attribute("data-t-us")) > round(later * US_PER_H)

    assert severe_logs(browser) == []
    browser.execute_script("console.error('probe: the browser log is read')")
    assert any("probe" in e["message"] for e in severe_logs(browser))  # the check above is not vacuous

    height = browser.execute_script("return document.documentElement.scrollHeight")
    browser.set_window_size(1400, min(int(height) + 40, 4000))
    png = tmp_path / "viewer.png"
    assert browser.save_screenshot(str(png)) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    print(f"screenshot: {png}")


def test_side_by_side_in_headless_chromium(browser, explained_replay, other_replay, tmp_path):
    reps = [load_replay(explained_replay), load_replay(other_replay)]
    html = write_viewer([explained_replay, other_replay], tmp_path / "compare.html")
    open_viewer(browser, html)
    t = float(reps[1].decisions["t_h"].iloc[len(reps[1].decisions) // 2])
    move_slider(browser, t)
    for pane, rep in zip(("p0", "p1"), reps):
        assert_matches_replay_at(browser, rep, t, pane)
    assert by_id(browser, "p1").find_element("css selector", "h2").text.startswith("switch-greedy")
    assert severe_logs(browser) == []
