"""The one-page HTML report in a real headless browser (Debian's chromium, its chromedriver, selenium).

One browser for the module, quit in a finalizer; the last test checks that no
chromium process of this test process is left.  Skips, saying why, where
chromium, chromedriver or selenium are missing (.ci/run installs them with apt).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import struct
import time
from pathlib import Path
from typing import Any

import pytest

from corral import assemble, load, runs, simulate
from corral.cli import main

selenium = pytest.importorskip("selenium", reason="selenium is not installed (pip install -e '.[test]')")
from selenium import webdriver  # noqa: E402
from selenium.common.exceptions import NoAlertPresentException, WebDriverException  # noqa: E402
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
#: slow: the module takes about 7 s (measured: chromium starts in 2 s, the run and its report 1 s), over the
#: quick suite's budget for one file; one xdist worker runs it all (one browser)
pytestmark = [
    pytest.mark.skipif(
        CHROMIUM is None or DRIVER is None,
        reason="chromium or chromedriver is missing (apt-get install chromium chromium-driver)",
    ),
    pytest.mark.slow,
    pytest.mark.xdist_group("report-browser"),
]

HOSTILE = """<script>alert(1)</script> "quotes' </textarea> </script> <img src=x onerror=alert(2)>"""
WIDTH, HEIGHT = 1100, 900


def descendants(pid: int) -> dict[int, str]:
    """The processes below ``pid`` (from /proc), by pid, with their names."""
    parent: dict[int, int] = {}
    name: dict[int, str] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        comm_end = stat.rindex(")")
        fields = stat[comm_end + 2 :].split()
        if fields[0] == "Z":  # a zombie is gone, only not yet reaped
            continue
        parent[int(entry)] = int(fields[1])
        name[int(entry)] = stat[stat.index("(") + 1 : comm_end]
    out: dict[int, str] = {}
    todo = [pid]
    while todo:
        p = todo.pop()
        for c, pp in parent.items():
            if pp == p and c not in out:
                out[c] = name[c]
                todo.append(c)
    return out


@pytest.fixture(scope="module")
def driver(request: pytest.FixtureRequest) -> Any:
    opts = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(a)
    opts.add_argument(f"--window-size={WIDTH},{HEIGHT}")
    opts.binary_location = CHROMIUM
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        d = webdriver.Chrome(service=Service(DRIVER), options=opts)
    except WebDriverException as e:
        pytest.skip(f"chromium did not start: {str(e.msg or e).splitlines()[0]}")

    def quit() -> None:
        with contextlib.suppress(Exception):  # (the last test quits it first)
            d.quit()

    request.addfinalizer(quit)
    return d


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("browser") / "enclosing"
    sc = load("enclosing", ["duration=2", f"description={json.dumps(HOSTILE)}"])
    runs.save(simulate(assemble(sc), engine="reference"), d)
    s = json.loads((d / "summary.json").read_text())
    s["warnings"] = [HOSTILE]
    (d / "summary.json").write_text(json.dumps(s))
    assert main(["report", str(d)]) == 0
    return d


def console(driver: Any) -> list[dict[str, Any]]:
    return list(driver.get_log("browser"))


@pytest.fixture(scope="module")
def opened(driver: Any, run_dir: Path) -> Any:
    driver.get((run_dir / "report.html").as_uri())
    WebDriverWait(driver, 10).until(lambda d: d.execute_script("return !!window.corralPlayback"))
    return driver


def pixel(driver: Any, x: float, y: float) -> list[int]:
    """The canvas's colour at CSS pixel (x, y) of the canvas."""
    return list(
        driver.execute_script(
            "var c = document.getElementById('arena'), r = c.width / c.getBoundingClientRect().width;"
            "var copy = document.createElement('canvas'); copy.width = c.width; copy.height = c.height;"
            "var g = copy.getContext('2d', {willReadFrequently: true}); g.drawImage(c, 0, 0);"
            "return Array.from(g.getImageData(Math.round(arguments[0] * r), Math.round(arguments[1] * r), 1, 1).data);",
            x,
            y,
        )
    )


def robot_pixel(driver: Any, res: Any, data: dict[str, Any], frame: int, robot: int) -> tuple[float, float]:
    """A point inside robot ``robot``'s disc at ``frame``, off its heading mark (CSS pixels)."""
    import math

    k = data["index"][frame]
    x, y, th = (float(v) for v in res.pose[k, robot])
    r = res.scenario.followers[robot].robot.radius * 0.5
    cx, cy = driver.execute_script("return window.corralPlayback.toPixel(arguments[0], arguments[1])", x, y)
    ox, oy = driver.execute_script(
        "return window.corralPlayback.toPixel(arguments[0], arguments[1])", x - r * math.cos(th), y - r * math.sin(th)
    )
    assert abs(ox - cx) + abs(oy - cy) > 2  # the disc is drawn larger than a dot
    return ox, oy


def page_data(driver: Any) -> dict[str, Any]:
    return json.loads(driver.execute_script("return document.getElementById('corral-data').textContent"))


def test_no_console_errors(opened: Any) -> None:
    assert console(opened) == []  # not an error, not a CSP report: nothing at all


def test_slider_moves_the_robots(opened: Any, run_dir: Path) -> None:
    res = runs.load(run_dir)
    data = page_data(opened)
    canvas = opened.find_element(By.ID, "arena")
    slider = opened.find_element(By.ID, "slider")
    assert canvas.get_attribute("data-frame") == "0"
    before = opened.execute_script("return arguments[0].toDataURL()", canvas)
    at0 = robot_pixel(opened, res, data, 0, 0)
    assert pixel(opened, *at0)[:3] == [0x1F, 0x77, 0xB4]  # R1, subgroup G1's colour, where the log says
    slider.send_keys(Keys.END)
    last = len(data["t"]) - 1
    WebDriverWait(opened, 5).until(lambda d: canvas.get_attribute("data-frame") == str(last))
    after = opened.execute_script("return arguments[0].toDataURL()", canvas)
    assert after != before
    assert pixel(opened, *at0)[:3] != [0x1F, 0x77, 0xB4]  # R1 has left its start ...
    assert pixel(opened, *robot_pixel(opened, res, data, last, 0))[:3] == [0x1F, 0x77, 0xB4]  # ... for its end
    assert opened.find_element(By.ID, "time").text.startswith(f"t = {data['t'][-1]:.2f} s")
    slider.send_keys(Keys.HOME)
    WebDriverWait(opened, 5).until(lambda d: canvas.get_attribute("data-frame") == "0")
    assert opened.execute_script("return arguments[0].toDataURL()", canvas) == before


def test_play_advances_and_pause_stops(opened: Any) -> None:
    canvas = opened.find_element(By.ID, "arena")
    button = opened.find_element(By.ID, "play")
    assert canvas.get_attribute("data-frame") == "0"
    button.click()
    WebDriverWait(opened, 10).until(lambda d: int(canvas.get_attribute("data-frame")) > 0)
    button.click()
    assert button.text == "Play"
    paused = canvas.get_attribute("data-frame")
    time.sleep(0.3)
    assert canvas.get_attribute("data-frame") == paused
    assert console(opened) == []


def test_screenshot(opened: Any, tmp_path: Path) -> None:
    shot = tmp_path / "report.png"
    assert opened.save_screenshot(str(shot))
    head = shot.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    w, h = struct.unpack(">II", head[16:24])
    vw, vh = opened.execute_script(
        "return [Math.round(innerWidth * devicePixelRatio), Math.round(innerHeight * devicePixelRatio)]"
    )
    assert (w, h) == (vw, vh) and 0 < w <= WIDTH


def test_hostile_strings_show_as_text(opened: Any) -> None:
    header = opened.find_element(By.TAG_NAME, "header").text
    assert HOSTILE in header
    assert HOSTILE in opened.find_element(By.ID, "summary").text
    assert HOSTILE.replace('"', '\\"') in opened.find_element(By.CSS_SELECTOR, "#scenario pre").text  # TOML's escape
    assert opened.find_elements(By.CSS_SELECTOR, "img[src=x]") == []
    assert opened.find_elements(By.TAG_NAME, "textarea") == []
    with pytest.raises(NoAlertPresentException):
        opened.switch_to.alert.text  # noqa: B018
    assert console(opened) == []


def test_csp_blocks_a_script_that_got_in(driver: Any, run_dir: Path, tmp_path: Path) -> None:
    """Were a string ever left unescaped, its script would not run (and the console would say so)."""
    page = (run_dir / "report.html").read_text(encoding="utf-8")
    bad = tmp_path / "injected.html"
    bad.write_text(
        page.replace("</main>", "<script>window.injected = 1;</script><img src=x onerror='window.injected = 2'></main>")
    )
    driver.get(bad.as_uri())
    WebDriverWait(driver, 10).until(lambda d: d.execute_script("return !!window.corralPlayback"))  # its own runs
    assert driver.execute_script("return window.injected === undefined")
    logs = console(driver)
    assert logs and all("Content Security Policy" in e["message"] for e in logs)


def write_sweep(d: Path) -> Path:
    d.mkdir()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["run", "seed", "controller.mu", "status", "final_error", "convergence_time", "warnings"])
    for r, (mu, fe, ct) in enumerate([(0.1, "0.5", ""), (0.02, "2.0", "3.5"), (0.3, "10.0", "1.25")]):
        w.writerow([r, 0, mu, "complete", fe, ct, HOSTILE])
    (d / "runs.csv").write_text(buf.getvalue())
    assert main(["report", str(d)]) == 0
    return d / "report.html"


def column(driver: Any, i: int) -> list[str]:
    return [td.text for td in driver.find_elements(By.CSS_SELECTOR, f"#runs-table tbody td:nth-child({i + 1})")]


def test_sweep_table_sorts(driver: Any, tmp_path: Path) -> None:
    driver.get(write_sweep(tmp_path / "sweep").as_uri())
    heads = driver.find_elements(By.CSS_SELECTOR, "#runs-table thead th")
    assert [h.text for h in heads][:3] == ["run", "seed", "controller.mu"]
    assert column(driver, 4) == ["0.5", "2.0", "10.0"]
    heads[4].click()  # final_error: as numbers, not as text
    assert column(driver, 4) == ["0.5", "2.0", "10.0"] and heads[4].get_attribute("aria-sort") == "ascending"
    heads[4].click()
    assert column(driver, 4) == ["10.0", "2.0", "0.5"]
    heads[5].click()  # convergence_time: the empty cell last, either way
    assert column(driver, 5) == ["1.25", "3.5", ""]
    heads[5].click()
    assert column(driver, 5) == ["3.5", "1.25", ""]
    heads[2].click()
    assert column(driver, 2) == ["0.02", "0.1", "0.3"] and column(driver, 0) == ["1", "0", "2"]
    assert column(driver, 6) == [HOSTILE] * 3
    with pytest.raises(NoAlertPresentException):
        driver.switch_to.alert.text  # noqa: B018
    assert console(driver) == []


def test_no_browser_left(driver: Any) -> None:
    """Last: quitting the driver leaves no chromium (nor chromedriver) of this test process."""
    driver.quit()
    deadline = time.monotonic() + 10
    left = descendants(os.getpid())
    while any("chrom" in n for n in left.values()) and time.monotonic() < deadline:
        time.sleep(0.1)
        left = descendants(os.getpid())
    assert not any("chrom" in n for n in left.values()), left
