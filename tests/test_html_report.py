"""The one-page HTML report (corral.viz.html, corral report): its pure parts, without a browser.

tests/test_report_browser.py opens the same pages in a real headless chromium.
"""

from __future__ import annotations

import base64
import csv
import hashlib
import io
import json
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from corral import assemble, load, runs, simulate
from corral.cli import main
from corral.viz import html as report_html

#: What a hostile scenario or summary carries; none of it may become markup or run.
HOSTILE = """<script>alert(1)</script> "quotes' </textarea> </script> <img src=x onerror=alert(2)>"""


class Page(HTMLParser):
    """The page's elements as an independent parser sees them."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.scripts: list[tuple[dict[str, str | None], str]] = []
        self.styles: list[str] = []
        self.text: list[str] = []
        self._in: tuple[str, dict[str, str | None]] | None = None
        self._buf: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag in ("script", "style"):
            self._in, self._buf = (tag, a), []

    def handle_endtag(self, tag: str) -> None:
        if self._in is not None and tag == self._in[0]:
            body = "".join(self._buf)
            if tag == "script":
                self.scripts.append((self._in[1], body))
            else:
                self.styles.append(body)
            self._in = None

    def handle_data(self, data: str) -> None:
        if self._in is not None:
            self._buf.append(data)
        else:
            self.text.append(data)


def parse(page: str) -> Page:
    p = Page()
    p.feed(page)
    p.close()
    return p


def csp_of(p: Page) -> dict[str, list[str]]:
    metas = [a for t, a in p.tags if t == "meta" and (a.get("http-equiv") or "").lower() == "content-security-policy"]
    assert len(metas) == 1
    out: dict[str, list[str]] = {}
    for part in (metas[0]["content"] or "").split(";"):
        words = part.split()
        if words:
            out[words[0]] = words[1:]
    return out


def digest(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A rendezvous run folder whose description and summary carry HOSTILE."""
    d = tmp_path_factory.mktemp("run") / "rendezvous"
    sc = load("rendezvous", ["duration=0.5", f"description={json.dumps(HOSTILE)}"])
    res = simulate(assemble(sc), engine="reference")
    runs.save(res, d)
    s = json.loads((d / "summary.json").read_text())
    s["warnings"] = [HOSTILE, "second warning & <b>bold</b>"]
    s[HOSTILE] = HOSTILE  # a key of someone else's making
    (d / "summary.json").write_text(json.dumps(s))
    return d


@pytest.fixture(scope="module")
def run_page(run_dir: Path) -> str:
    assert main(["report", str(run_dir)]) == 0
    return (run_dir / "report.html").read_text(encoding="utf-8")


def test_csp_hashes_are_the_inline_contents(run_page: str) -> None:
    p = parse(run_page)
    policy = csp_of(p)
    code = [body for a, body in p.scripts if a.get("type") != "application/json"]
    assert len(code) == 1 and len(p.styles) == 1  # one script and one style of corral's own
    assert not any("src" in a for a, _ in p.scripts)
    assert policy["default-src"] == ["'none'"]
    assert policy["script-src"] == [digest(code[0])]
    assert policy["style-src"] == [digest(p.styles[0])]
    assert policy["img-src"] == ["data:"]
    # the data block is not a script the browser runs
    data = [a for a, _ in p.scripts if a.get("type") == "application/json"]
    assert [a.get("id") for a in data] == ["corral-data"]


def test_no_network_reference(run_page: str) -> None:
    p = parse(run_page)
    urls = [v for _, a in p.tags for k, v in a.items() if k in ("src", "href", "action", "data") and v]
    assert urls and all(u.startswith("data:image/png;base64,") for u in urls)  # the pictures, inline
    assert not any("http" in u for u in urls)
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:|//)""", run_page, re.I)


def test_hostile_strings_are_text(run_page: str) -> None:
    assert "<script>alert" not in run_page
    assert "<img src=x" not in run_page
    assert "</textarea>" not in run_page
    p = parse(run_page)
    assert not [t for t, _ in p.tags if t in ("img",) and _.get("src") == "x"]
    assert [t for t, _ in p.tags].count("script") == 2  # the data block and corral's own
    text = "".join(p.text)
    assert text.count(HOSTILE) >= 3  # the description (header and scenario), the warning, the key
    assert "second warning & <b>bold</b>" in text


def test_data_block_reads_back(run_dir: Path, run_page: str) -> None:
    p = parse(run_page)
    (raw,) = [body for a, body in p.scripts if a.get("id") == "corral-data"]
    assert "<" not in raw and ">" not in raw and "&" not in raw
    data = json.loads(raw)
    res = runs.load(run_dir)
    assert data["robots"]["count"] == res.M == 4
    assert data["index"] == list(range(len(res.t)))  # a short run: every sample
    assert data["t"] == pytest.approx(res.t.tolist(), abs=1e-4)


def decode(b64: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), dtype="<u2")


def test_poses_to_a_millimetre_and_headings(run_dir: Path) -> None:
    res = runs.load(run_dir)
    data = report_html.playback_data(res)
    k = np.array(data["index"])
    q = decode(data["robots"]["poses"]).reshape(len(k), res.M, 3).astype(float)
    x0, y0 = data["origin"]
    assert np.abs(x0 + q[..., 0] * data["step"] - res.pose[k, :, 0]).max() <= 0.0005 + 1e-9
    assert np.abs(y0 + q[..., 1] * data["step"] - res.pose[k, :, 1]).max() <= 0.0005 + 1e-9
    th = q[..., 2] * 2 * np.pi / 65536 - np.pi
    assert np.abs(np.angle(np.exp(1j * (th - res.pose[k, :, 2])))).max() < 1e-3
    t = decode(data["targets"]["xy"]).reshape(len(k), len(res.targets), 2)
    assert np.abs(x0 + t[..., 0] * data["step"] - res.x_E[k, :, 0]).max() <= 0.0005 + 1e-9


def test_thinning_caps_frames_and_values(monkeypatch: pytest.MonkeyPatch) -> None:
    res = simulate(assemble(load("rendezvous", ["duration=5"])), engine="reference")
    monkeypatch.setattr(report_html, "MAX_FRAMES", 40)
    assert len(res.t) == 101
    data = report_html.playback_data(res)
    assert len(data["t"]) == 40 and data["refs"] is not None
    assert data["t"][0] == 0.0 and data["t"][-1] == pytest.approx(float(res.t[-1]))
    monkeypatch.setattr(report_html, "MAX_VALUES", 400)  # 4 robots x 3 + a target x 2 = 14 a frame, refs 8 more
    small = report_html.playback_data(res)
    assert small["refs"] is None  # the references go before frames do
    assert len(small["t"]) == 400 // 14 and small["values"] <= 400
    monkeypatch.setattr(report_html, "DOTS_ABOVE", 3)
    assert report_html.playback_data(res)["robots"]["stride"] == 2  # positions only


def test_non_finite_poses_are_missing() -> None:
    q = report_html.quantise(np.array([np.nan, np.inf, -1.0, 0.0015, 1e9]), 0.0, 0.001)
    assert q.tolist() == [65535, 65535, 0, 2, 65534]


def test_json_block_escapes() -> None:
    text = report_html.json_block({"a": "</script><!-- & \u2028\u2029"})
    assert not set(text) & set("<>&\u2028\u2029")
    assert json.loads(text) == {"a": "</script><!-- & \u2028\u2029"}


def test_check_section_is_corral_check(run_dir: Path, run_page: str, capsys: pytest.CaptureFixture[str]) -> None:
    """The page shows what corral check prints of the folder's scenario, and its JSON's sections."""
    capsys.readouterr()
    assert main(["check", str(run_dir / "scenario.toml"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    text = "".join(parse(run_page).text)
    for g in rep["guarantees"]:
        assert g["statement"] in text and g["reference"] in text
    for key in ("theorem1", "spectral_radius", "control_period", "subgroup_order"):
        assert key in text
    assert main(["check", str(run_dir / "scenario.toml")]) == 0
    printed = capsys.readouterr().out.strip()
    assert printed.splitlines()[1] in text


def test_report_cli_lines(tmp_path: Path, run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a corral run or sweep folder" in err
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    out = tmp_path / "elsewhere.html"
    assert main(["report", str(run_dir), "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert out.read_text().startswith("<!DOCTYPE html>")


def sweep_dir(tmp_path: Path) -> Path:
    """A sweep folder of a hand-written runs.csv (a hostile cell and header too)."""
    d = tmp_path / "sweep"
    d.mkdir()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["run", "seed", "controller.mu", "status", "final_error", "convergence_time", HOSTILE])
    for r, (mu, fe, ct) in enumerate([(0.1, 0.5, ""), (0.02, 2.0, "3.5"), (0.3, 10.0, "1.25")]):
        w.writerow([r, 0, mu, "complete", fe, ct, HOSTILE])
    (d / "runs.csv").write_text(buf.getvalue())
    return d


def test_sweep_report(tmp_path: Path) -> None:
    d = sweep_dir(tmp_path)
    assert main(["report", str(d)]) == 0
    page = (d / "report.html").read_text()
    assert "<script>alert" not in page
    p = parse(page)
    assert csp_of(p)["script-src"] == [digest(next(b for a, b in p.scripts if a.get("type") != "application/json"))]
    heads = [t for t, a in p.tags if t == "th" and a.get("scope") == "col"]
    assert len(heads) == 7
    assert "".join(p.text).count(HOSTILE) == 4  # the header and three cells
    assert report_html.sweep_keys(["run", "seed", "controller.mu", "status"]) == ["controller.mu"]
