"""The report as an engineer reads it (issue 20 item 5): the overview draws the banded
estimates, one window is drawn once, the calibration table is ``calibrate``'s, lags
at the search limit say so, defaulted parameters say so, no empty headings, a fleet
page that fits the page with the fitted values against the truth, and a C_i that was
not learnt said as such."""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import SHARED

from clutchcal.cli import main

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def run(*args):
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return r


def empty_headings(html: str) -> list[str]:
    """Headings with nothing under them before the next heading of the same or a
    higher level (or the page's end)."""
    s = re.sub(r'src="data:[^"]*"', 'src=""', html)
    heads = [(m.start(), m.end(), int(m.group(1)), m.group(2))
             for m in re.finditer(r"<h([1-6])[^>]*>(.*?)</h\1>", s, re.DOTALL)]
    out = []
    for i, (_, b, lvl, text) in enumerate(heads):
        nxt = heads[i + 1] if i + 1 < len(heads) else None
        between = re.sub(r"\s+", "", s[b:nxt[0] if nxt else s.index("</body>")])
        if not between and (nxt is None or nxt[2] <= lvl):
            out.append(text)
    return out


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """paper.csv with its params.toml beside it, as a user has them."""
    d = tmp_path_factory.mktemp("reader")
    for f in ("paper.csv", "params.toml"):
        shutil.copy(SAMPLES / f, d / f)
    run("report", d / "paper.csv", "-o", d / "rep", "--format", "svg")
    return d


def html_of(d: Path) -> str:
    return (d / "rep" / "index.html").read_text(encoding="utf-8")


def test_the_overview_draws_the_banded_estimates(paper):
    svg = (paper / "rep" / "figures" / "overview.svg").read_text()
    for k in ("Kalman", "RTS smoother"):
        assert f"{k} estimate" in svg and f"{k} ±2σ" in svg


def test_the_overview_band_is_decimated_and_keeps_every_excursion():
    from clutchcal.report.plots.drive import BAND_POINTS, band_envelope

    n = 3_600_000                                     # 1 h at 1 kHz
    t = np.arange(n) * 1e-3
    x = np.sin(t)
    sigma = np.full(n, 1.0)
    sigma[1_234_567] = 50.0                           # one sample's wide band
    (tt, lo, hi), = band_envelope(t, x, sigma, ((0, n),))
    assert tt.size <= BAND_POINTS
    assert hi.max() == pytest.approx(x[1_234_567] + 100.0)
    assert lo.min() <= (x - 2 * sigma).min() and hi.max() >= (x + 2 * sigma).max()


def test_one_window_is_drawn_once(paper):
    from clutchcal.report.build import SAME_WINDOW

    html = html_of(paper)
    spans = [(float(a), float(b)) for a, b in re.findall(
        r"<figcaption>[^<]* in paper\.csv, (\d+\.\d+)–(\d+\.\d+) s", html)]
    assert len(spans) >= 5
    for i, (a, b) in enumerate(spans):
        for c, d in spans[i + 1:]:
            inter, union = min(b, d) - max(a, c), max(b, d) - min(a, c)
            assert inter / union < SAME_WINDOW, ((a, b), (c, d))
    # the paper drive's 26.9-30.6 s is one launch, named with its other detections
    assert re.search(r"27\.\d\d–30\.\d\d s: [^<]*also detected as: Charge mode", html)


def test_the_calibration_table_is_calibrates_output(paper, tmp_path):
    html = html_of(paper)
    out = run("calibrate", paper / "paper.csv", "-o", tmp_path / "cal.toml").output
    lines = out[out.index("quantity"):].splitlines()
    widths = [len(w) for w in lines[1].split("  ")]
    rows = 0
    for line in lines[2:]:
        if not line.strip() or line.startswith(("wrote", "calibrate:")):
            break
        pos, cells = 0, []
        for w in widths:
            cells.append(line[pos:pos + w].strip())
            pos += w + 2
        name, value, stderr = cells[:3]
        row = re.escape(f"<td>{name}</td><td class=\"n\">{value}</td>"
                        f"<td class=\"n\">{stderr}</td>")
        assert re.search(row, html.replace("&gt;", ">").replace("&#x27;", "'")), line
        rows += 1
    assert rows >= 8
    assert "vehicle inertia J_v [kg m²]" in html
    # and the J_v figure is drawn from that fit, not a second one
    jv = re.search(r"vehicle inertia J_v \[kg m²\]</td><td class=\"n\">([\d.]+)</td>"
                   r"<td class=\"n\">([\d.]+)</td>", html)
    svg = (paper / "rep" / "figures" / "vehicle-inertia.svg").read_text()
    assert f"J_v = {float(jv.group(1)):.4g} ± {float(jv.group(2)):.2g}" in svg


def test_a_lag_at_the_search_limit_is_at_least_the_limit():
    from clutchcal.report.compute import MAX_LAG, lag_seconds
    from clutchcal.report.tables import lag_text

    t = np.arange(0, 20, 0.01)
    ref = np.sin(0.7 * t) + np.sin(2.3 * t)
    late = np.interp(t - 0.8, t, ref)                 # 800 ms late, beyond ±500 ms
    lag = lag_seconds(late, ref, 0.01)
    assert lag == pytest.approx(MAX_LAG)
    assert lag_text(lag) == "≥ 500" and lag_text(-lag) == "≤ −500"
    assert lag_text(0.1234) == "123" and lag_text(float("nan")) == ""
    # the lag tables of the page and of rms.md read it so
    from clutchcal.report.tables import kind_matrix

    data = SimpleNamespace(estimators=("forward", "kalman"))
    by_kind = {"launch": {"lag_s": {"forward": MAX_LAG, "kalman": 0.02}}}
    assert kind_matrix(data, "lag_s", ".0f", 1e3, by_kind)[1] == [
        ("forward", ["≥ 500"]), ("kalman", ["20"])]


def test_defaulted_parameters_say_built_in_default(tmp_path):
    from clutchcal.params import load_params
    from clutchcal.report.page import observer_gains

    text = (SAMPLES / "params.toml").read_text() + "\n[observer]\nfeedback_gain = 12.0\n"
    (tmp_path / "p.toml").write_text(text)
    p = load_params(tmp_path / "p.toml")
    rows = {k: src for k, _, src in observer_gains(SimpleNamespace(params=p,
                                                                   calibration=None))}
    assert rows["[observer] feedback_gain"] == f"parameter file ({p.source})"
    assert rows["[observer] forward_bandwidth"] == "built-in default"
    assert sum(src == "built-in default" for src in rows.values()) == len(rows) - 1


def test_no_empty_headings_on_the_sample_log(paper):
    assert empty_headings(html_of(paper)) == []
    assert "set by the file" in html_of(paper)


OBD2 = SHARED / "reference" / "mdf"


@pytest.mark.skipif(not (OBD2 / "obd2_canedge_sample.mf4").exists(),
                    reason="../shared/reference/mdf is absent")
def test_the_real_obd2_report_has_no_empty_heading_and_says_ci_was_not_learnt(tmp_path):
    pytest.importorskip("asammdf")
    src = (Path(__file__).resolve().parents[1] / "cli"
           / "test_cli_engine_only_real_log.py").read_text()
    (tmp_path / "m.toml").write_text(re.search(r'MAP = """(.*?)"""', src, re.DOTALL).group(1))
    run("report", OBD2 / "obd2_canedge_sample.mf4", "--dbc", OBD2 / "obd2_mode01.dbc",
        "--map", tmp_path / "m.toml", "-o", tmp_path / "rep", "--format", "svg")
    html = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    assert empty_headings(html) == []
    assert "C_i not learnt (no idle-charging window)" in html
    assert not list((tmp_path / "rep" / "figures").glob("torque-constant.*"))


def _row(i, **kw):
    from clutchcal.evaluation.fleet import FleetRow

    names = ("nominal_raw", "nominal_scaled", "forward", "forward_feedforward", "reverse",
             "combined", "combined_paper", "kalman", "smoother")
    return FleetRow(f"/data/fleet-with-a-long-name/v{i:03d}/drive1.parquet", f"v{i:03d}",
                    1000, {k: 20.0 + j for j, k in enumerate(names)}, {},
                    kw.get("fitted", {}),
                    {"torque_constant": 1.1, "sensor_inertia": 0.035,
                     "equivalent_inertia": 180.0, "shaft_stiffness": 12000.0},
                    {"transmission": "DCT", "gears": 7, "rate": 100, "mass": 1600,
                     "torque_constant_source": kw.get("ci", "log's idle charging")})


def test_the_fleet_table_fits_the_page_with_the_fits_against_the_truth():
    from clutchcal.report.fleet_page import rows_html

    fitted = {"torque_constant": 1.08, "sensor_inertia": 0.036,
              "equivalent_inertia": 182.0, "shaft_stiffness": 11500.0}
    html = rows_html([_row(0, fitted=fitted), _row(1, ci="none available (no "
                      "calibration, no idle-charging window): C_i = 1")], {})
    assert "overflow-x" not in html
    tables = re.findall(r"<table>.*?</table>", html, re.DOTALL)
    assert len(tables) == 2
    for tab in tables:                 # no more columns than a 1040 px page holds
        assert len(re.findall(r"<th", tab.split("</tr>")[0])) <= 11
    for head in ("J_s<br>fit / true", "J_v<br>fit / true", "k_o<br>fit / true"):
        assert head in tables[1]
    assert "0.0360 / 0.0350" in html and "182.0 / 180.0" in html
    assert "11500 / 12000" in html
    # C_i never learnt on v001: said, not scored as a 1.0-vs-1.1 error
    v1 = tables[1].split("<tr>")[-1]
    assert "v001" in v1
    assert "C_i not learnt (no idle-charging window)" in v1 and "1.000" not in v1
