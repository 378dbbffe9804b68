"""The web view in a real browser (headless Chromium, driven by Playwright): the page of a
running 10-robot swarm shows robots moving, the on-time count rising and a clicked robot's
bundle; the page of that run's report scrubs its timeline. Skipped, saying why, only where
no Chromium or no Playwright could be installed (.ci/run installs both)."""
from __future__ import annotations

import json
import os
import re
import selectors
import shutil
import signal
import subprocess
import sys
import time

import pytest

sync_api = pytest.importorskip("playwright.sync_api",
                               reason="Playwright is not installed (pip install '.[test]')")
CHROMIUM = next(filter(None, (shutil.which(n) for n in ("chromium", "chromium-browser"))), None)
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no Chromium to drive (apt-get "
                                "install chromium; .ci/run does as root)")
URL = re.compile(r"http://\S+")


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture
def page(browser):
    p = browser.new_page(viewport={"width": 1280, "height": 900})
    errors: list[str] = []
    p.on("pageerror", lambda e: errors.append(str(e)))
    yield p
    p.close()
    assert not errors, errors


def _serve(argv: list[str]) -> tuple[subprocess.Popen, str]:
    """Start a gcbha command that serves the page; its URL, from the line it prints."""
    proc = subprocess.Popen([sys.executable, "-m", "gcbha", *argv], stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    sel = selectors.DefaultSelector()
    sel.register(proc.stderr, selectors.EVENT_READ)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and sel.select(deadline - time.monotonic()):
        line = proc.stderr.readline()
        if not line:
            break
        if (m := URL.search(line)) is not None:
            return proc, m.group(0)
    proc.kill()
    pytest.fail(f"gcbha {' '.join(argv)} printed no URL: {proc.stderr.read()}")


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _until(page, predicate: str, arg=None, timeout: float = 20.0) -> None:
    """Poll a JavaScript function of the page until it holds (the page's policy forbids the
    string evaluation a waiting predicate of the driver would need)."""
    deadline = time.monotonic() + timeout
    while not page.evaluate(predicate, arg):
        if time.monotonic() > deadline:
            pytest.fail(f"the page never showed: {predicate}")
        time.sleep(0.1)


def _text(element: str) -> str:
    return f"document.getElementById('{element}').textContent"


def _drawn(page) -> dict:
    """Where the page last drew each robot (canvas pixels) and in which state."""
    return page.evaluate("() => window.gcbhaView.drawn")


MOVED = ("(first) => Object.entries(window.gcbhaView.drawn).some(([k, v]) => "
         "first[k] && (first[k][0] !== v[0] || first[k][1] !== v[1]))")
IMAGE = "() => document.getElementById('map').toDataURL()"
# where each robot was drawn and the canvas, read in one go (no frame is drawn between)
DRAWN_AND_IMAGE = ("() => [window.gcbhaView.drawn, "
                   "document.getElementById('map').toDataURL()]")


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A 10-robot swarm on a virtual clock slowed to 10 time units per second, its page,
    and where its report will be."""
    path = tmp_path_factory.mktemp("live") / "report.json"
    proc, url = _serve(["swarm", "--agents", "10", "--tasks", "20", "--web", "0",
                        "--web-speed", "10", "--quiet", "--report", str(path)])
    yield proc, url, path
    if proc.poll() is None:
        _stop(proc)


def test_live_page_of_a_running_swarm(page, live_run):
    proc, url, report = live_run
    page.goto(url)
    _until(page, "() => Object.keys(window.gcbhaView.drawn).length === 10")
    first, image = page.evaluate(DRAWN_AND_IMAGE)
    _until(page, MOVED, first)  # robots move
    assert page.evaluate(IMAGE) != image
    _until(page, f"() => Number({_text('heard')}) > 0 && {_text('wall')} !== '-'")
    on_time = int(page.inner_text("#on_time"))
    _until(page, f"() => Number({_text('on_time')}) > {on_time}", timeout=25)  # it rises
    page.click("#pause")  # the virtual clock stops: robots stay where they are drawn
    page.wait_for_selector("#status:text('paused')")
    still = now = None
    for _ in range(20):
        time.sleep(0.4)
        now = _drawn(page)
        if now == still:
            break
        still = now
    assert now == still, "robots still moved with the clock paused"
    busy = [k for k, v in now.items() if v[2] in ("committed", "carrying", "waiting")]
    assert busy, now
    box = page.locator("#map").bounding_box()
    x, y, _ = now[busy[0]]
    page.mouse.click(box["x"] + x, box["y"] + y)  # click a robot: its details
    page.wait_for_selector("#robot-detail:not([hidden])")
    assert page.inner_text("#robot-id") == busy[0]
    _until(page, "() => document.querySelector('#bundle li') !== null")
    bundle = page.inner_text("#bundle")
    assert "piece" in bundle or "group" in bundle, bundle
    assert page.locator("#messages-list li").count() >= 1
    page.click("#pause")  # play, as fast as it goes: the run ends and writes its report
    page.select_option("#speed", "max")
    assert proc.wait(90) == 0 and report.exists()


@pytest.fixture(scope="module")
def report_file(live_run):
    """The live run's report, once it ran to its end."""
    proc, _, path = live_run
    assert proc.wait(120) == 0
    return path, json.loads(path.read_text())


def test_report_page_scrubs_its_timeline(page, report_file):
    path, report = report_file
    proc, url = _serve(["view", str(path), "--web", "0"])
    try:
        page.goto(url)
        _until(page, "() => Object.keys(window.gcbhaView.drawn).length === 10")
        slider = page.locator("#slider").bounding_box()
        times, drawn = [], []
        for share in (0.05, 0.5):  # click the slider: the page shows that time of the run
            before = page.inner_text("#t")
            page.mouse.click(slider["x"] + slider["width"] * share,
                             slider["y"] + slider["height"] / 2)
            _until(page, f"() => {_text('t')} !== '{before}'")
            times.append(float(page.inner_text("#t")))
            drawn.append(_drawn(page))
        assert times[0] < times[1] and drawn[0] != drawn[1]
        page.focus("#slider")
        page.keyboard.press("End")  # to the end of the run: every on-time delivery counted
        end = report["stats"]["end_time"]
        _until(page, f"() => Number({_text('t')}) >= {end - 0.1}")
        on_time = sum(not d["late"] for d in report["execution"]["delivered"])
        assert on_time and int(page.inner_text("#on_time")) == on_time
        page.keyboard.press("Home")
        _until(page, f"() => {_text('t')} === '0.0'")
        assert page.inner_text("#on_time") == "0"
    finally:
        _stop(proc)
