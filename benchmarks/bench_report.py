"""The size of ``corral report``'s page and the time to build it (issue 19, item 3).

For enclosing, transport and a generated swarm of 10^4 unicycles (a short run),
each saved as a run folder first (not timed):

- page: the bytes of ``report.html`` and the seconds of ``corral report DIR`` in
  this process (loading the folder, the check report of its scenario, the page);
- playback: the pose data the page carries (its base64 uint16 arrays), against
  the baseline of the same run: every logged sample of every channel drawn, un-thinned,
  at the same 1 mm precision (``unthinned_values`` x 2 bytes x 4/3 for base64), and
  as a JSON list of floats as ``np.round(x, 3).tolist()`` would write them;
- browser (when chromium, chromedriver and selenium are there): seconds from
  ``driver.get`` to the playback drawn (best of 3, one browser).

    .venv/bin/python benchmarks/bench_report.py [--swarm 10000] [--duration 2]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import corral
from corral import runs
from corral.cli import main
from corral.viz import html as report_html


def folder(name: str, overrides: list[str], where: Path) -> Path:
    res = corral.simulate(corral.assemble(corral.load(name, overrides)))
    d = where / name
    runs.save(res, d)
    return d


def json_floats_bytes(res: corral.Result) -> int:
    """The un-thinned poses as JSON floats rounded to 1 mm (the naive page)."""
    arrays = [res.pose if res.pose is not None else res.x_F[:, :, [0, 2]], res.x_E[:, :, [0, 2]], res.ref[:, :, [0, 2]]]
    if "boxes" in res.arrays:
        arrays.append(res.arrays["boxes"])
    return sum(len(json.dumps(np.round(a, 3).tolist())) for a in arrays)


def browser() -> object | None:
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        return None
    chromium, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if chromium is None or driver is None:
        return None
    opts = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1200,900"):
        opts.add_argument(a)
    opts.binary_location = chromium
    return webdriver.Chrome(service=Service(driver), options=opts)


def load_time(driver: object, page: Path, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        driver.get(page.as_uri())  # type: ignore[attr-defined]
        while not driver.execute_script("return !!window.corralPlayback"):  # type: ignore[attr-defined]
            time.sleep(0.005)
        best = min(best, time.perf_counter() - t0)
    return best


def main_() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--swarm", type=int, default=10_000, help="robots of the swarm (a multiple of 10)")
    ap.add_argument("--duration", type=float, default=2.0, help="the swarm's simulated seconds")
    args = ap.parse_args()
    cases = [
        ("enclosing", []),
        ("transport", []),
        ("swarm", [f"swarm.subgroups={args.swarm // 10}", "swarm.size=10", f"duration={args.duration}"]),
    ]
    drv = browser()
    print(f"corral {corral.__version__}; browser: {'chromium' if drv is not None else 'none (skipped)'}")
    head = (
        f"{'scenario':10s} {'robots':>7s} {'samples':>8s} {'frames':>6s} {'page MB':>8s} {'build s':>8s} "
        f"{'poses MB':>9s} {'unthinned MB':>13s} {'as JSON MB':>11s} {'load s':>7s}"
    )
    print(head)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for name, overrides in cases:
                d = folder(name, overrides, Path(tmp))
                res = runs.load(d)
                t0 = time.perf_counter()
                with contextlib.redirect_stdout(io.StringIO()):  # (the page's path)
                    assert main(["report", str(d)]) == 0
                build = time.perf_counter() - t0
                page = d / "report.html"
                data = report_html.playback_data(res)
                poses = sum(
                    len(x or "")
                    for x in (
                        data["robots"]["poses"],
                        data["targets"]["xy"],
                        data["refs"],
                        (data["boxes"] or {}).get("poses"),
                    )
                )
                unthinned = data["unthinned_values"] * 2 * 4 / 3
                naive = json_floats_bytes(res)
                load = load_time(drv, page) if drv is not None else float("nan")
                print(
                    f"{name:10s} {res.M:7d} {len(res.t):8d} {len(data['t']):6d} {page.stat().st_size / 1e6:8.2f} "
                    f"{build:8.2f} {poses / 1e6:9.2f} {unthinned / 1e6:13.2f} {naive / 1e6:11.2f} {load:7.2f}",
                    flush=True,
                )
    finally:
        if drv is not None:
            drv.quit()  # type: ignore[attr-defined]


if __name__ == "__main__":
    sys.exit(main_())
