"""report.html: claims, warnings and tables in Python, then the page itself in headless Chromium.

The browser test needs Debian's ``chromium`` and ``chromium-driver`` and the
``selenium`` package.  Without them it is skipped, with the reason, unless
``QPBENCH_REQUIRE_BROWSER=1`` (set by ``.ci/run``), which makes it fail.

Run as a script, this module takes a screenshot of a report:
``python tests/integration/test_report_html.py DIR/report.html docs/report.png``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from qpbench.report import claims, html_parts
from qpbench.report import html as html_report
from qpbench.cli import cli
from qpbench.common import verdicts
from qpbench.report.tables import markdown_table, terminal_rows
from qpbench.sim import safety

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
#: Flags of a headless Chromium that needs no display, no sandbox (root in a container) and no
#: network.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-dev-shm-usage",
)
BACKENDS = ("daqp-native", "vprnn")


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """A real 0.2 s comparison of two backends; its folder holds report.html."""
    out = tmp_path_factory.mktemp("report") / "sinusoid"
    result = CliRunner().invoke(
        cli,
        [
            "compare",
            "sinusoid",
            "--solvers",
            ",".join(BACKENDS),
            "--out",
            str(out),
            "--duration",
            "0.2",
            "--no-mu-gain",
            "--jobs",
            "1",
        ],
        catch_exceptions=False,
    )
    assert result.exit_code == 0, result.output
    return out


def summary(backend, **values):
    base = {
        "backend": backend,
        "ticks": 1000,
        "tip_max_mm": 0.01,
        "rcm_max_mm": 0.005,
        "tip_rms_mm": 0.003,
        "rcm_rms_mm": 0.001,
        "mu_mean": 0.30,
        "convergence_time_s": 0.0,
        "failures": 0,
        "limit_violations": 0,
    }
    return {**base, **values}


# ---------------------------------------------------------------- without a browser


def test_claims_agree_and_disagree_with_the_numbers():
    rows = [
        summary("daqp-native", convergence_time_s=0.25),
        summary("vprnn", tip_rms_mm=0.002, convergence_time_s=0.3),
        summary("rnn", tip_max_mm=13.9, rcm_max_mm=16.8, tip_rms_mm=8.8, convergence_time_s=None),
        summary("slow", convergence_time_s=0.5, tip_rms_mm=0.001),
    ]  # an offset start: every run has something to converge from
    graded = {c["backend"]: c for c in claims.check_claims(rows)}
    assert graded["daqp-native"]["tip"].agree and graded["daqp-native"]["rcm"].agree
    assert graded["rnn"]["tip"].agree is False and graded["rnn"]["rcm"].agree is False
    assert graded["vprnn"]["best"] is None and graded["vprnn"]["convergence"] is None
    # vprnn better on tip RMS, equal on the rest: agree; worse on tip RMS than "slow": disagree.
    assert graded["daqp-native"]["best"].agree and "better" in graded["daqp-native"]["best"].detail
    assert graded["slow"]["best"].agree is False and "worse" in graded["slow"]["best"].detail
    # 0.3 s against 0.25 s: slower; against not converged: agree; against 0.5 s: faster.
    assert graded["daqp-native"]["convergence"].agree is False
    assert graded["rnn"]["convergence"].agree and graded["slow"]["convergence"].agree


def test_convergence_is_not_judged_on_a_start_on_the_path():
    """docs/report.md: on the path every backend converges at t = 0; an offset start can tell."""
    on_path = [summary("daqp-native"), summary("vprnn"), summary("rnn", convergence_time_s=None)]
    assert claims.starts_on_path(on_path)
    for graded in claims.check_claims(on_path):
        verdict = graded["convergence"]
        assert verdict is None or (verdict.agree is None and "start on the path" in verdict.reason)
    started = [{**s, "start_tip_mm": 6.2, "start_rcm_mm": 3.5} for s in on_path]
    assert not claims.starts_on_path(started)  # the start errors decide where they are known
    assert claims.starts_on_path([{**s, "start_tip_mm": 0.4, "start_rcm_mm": 0.2} for s in on_path])
    page = html_parts.claims_html(on_path)
    assert 'class="not-judged"' in page and "not judged <small>the runs start on the path" in page
    count = "VPRNN fastest convergence</b>: agree for 0 of 0 backends judged; not judged for 2"
    assert count in page
    assert 'class="disagree" data-v="disagree" title="VPRNN 0.000 s' not in page


def test_a_crashed_run_or_a_missing_metric_is_not_judged():
    rows = [summary("vprnn"), {"backend": "boom", "error": "Boom"}, summary("a", mu_mean=None)]
    graded = {c["backend"]: c for c in claims.check_claims(rows)}
    assert all(graded["boom"][k].agree is None for k in ("tip", "rcm", "best", "convergence"))
    assert graded["boom"]["tip"].reason == "boom crashed"
    assert graded["a"]["best"].agree is None and "mu n/a" in graded["a"]["best"].reason


def test_one_vocabulary_for_verdicts_in_the_terminal_the_markdown_and_the_page():
    rows = [
        summary("good", safe=True),
        summary("bad", safe=False, convergence_time_s=None),
        summary("old"),
    ]
    md = markdown_table(rows)
    page = html_parts.table_html(rows, html_report.compare_columns(rows), "summary")
    terminal = {r[0]: r for r in terminal_rows(rows)}
    good, bad, old = md.splitlines()[2:]
    assert good.endswith("| safe |") and bad.endswith("| UNSAFE |") and old.endswith("| - |")
    assert "| not converged |" in bad and "True" not in md and "False" not in md
    assert ">safe</td>" in page and ">UNSAFE</td>" in page and ">not converged</td>" in page
    assert terminal["good"][-1].endswith("/safe") and terminal["bad"][-1].endswith("/UNSAFE")
    assert terminal["old"][-1].endswith("/-")  # a summary written before the key
    assert safety.warning_label("bad", safety.Notice("RCM error", True)) == "bad UNSAFE"
    assert (verdicts.safety_word(True), verdicts.safety_word(False)) == ("safe", "UNSAFE")


def test_a_warning_gives_its_time_once():
    row = summary(
        "vprnn-paper",
        held_ticks=9150,
        held_first_s=0.85,
        failures=9150,
        first_failure="neural state diverged: residual grew (t = 0.851 s, gamma = 2.34e+03) "
        "(t = 0.850 s)",
    )
    (line,) = [w for w in html_report.run_warnings([row]) if "held" in w]
    assert line == (
        "vprnn-paper UNSAFE: 9150 ticks held (backend failed) from t = 0.850 s: neural state "
        "diverged: residual grew (t = 0.851 s, gamma = 2.34e+03)"
    )
    assert line.count("0.850") == 1


def test_equal_metrics_are_not_better():
    verdict = claims.best_verdict(
        summary("vprnn", tip_rms_mm=0.003 * 1.005), summary("daqp-native")
    )
    assert not verdict.agree and verdict.detail.count("equal") == 3


def test_warnings_name_failures_violations_and_safety_keys():
    rows = [
        summary("ok"),
        summary("held", failures=9150, first_failure="diverged (t = 0.850 s)"),
        summary("wild", limit_violations=3, limit_violation_max=0.2),
        summary("unsafe", safe=False, rcm_breach_s=0.25, held_ticks=12),
        summary(
            "split",
            safe=True,
            command_violations=0,
            measured_violations=4,
            measured_limit_pct=1.0,
            measured_violation_first_s=0.5,
            measured_excess_pct=3.0,
            measured_excess_max=0.06,
            tip_breach_s=1.5,
            tip_breach_first_s=0.2,
            tip_max_mm=65.0,
            accel_violations=2,
            accel_violation_first_s=0.0,
            accel_max=216.0,
            accel_max_ratio=19.6,
        ),
        {"backend": "crash", "error": "Boom"},
    ]
    text = "\n".join(html_report.run_warnings(rows))
    assert "ok:" not in text and "ok UNSAFE" not in text
    assert "held: 9150 of 1000 ticks failed" in text and "diverged" in text
    assert (
        "wild UNSAFE: 3 ticks beyond a joint limit (worst excess 0.2 rad/s or rad; the measured "
        "state, in a "
        "summary written before"
    ) in text
    assert "unsafe UNSAFE: RCM error above 1 mm for 0.250 s (max 0.005 mm)" in text
    assert "unsafe UNSAFE: 12 ticks held (backend failed)" in text
    assert "crash: run crashed: Boom" in text
    assert "split UNSAFE" not in text  # the terminal's words: the plant's, tip, acceleration
    for line in (
        "measured joint state beyond a limit by more than 1 % on 4 ticks from t = 0.500 s",
        "tip error above 5 mm for 1.500 s from t = 0.200 s (max 65 mm): the tip lags",
        "commanded acceleration above the robot's limit on 2 ticks from t = 0.000 s",
    ):
        assert f"split: {line}" in text


def test_an_acceleration_beyond_the_limit_is_flagged_in_the_tables():
    rows = [
        summary("fast", accel_max=216.0, accel_violations=1, accel_max_ratio=19.6),
        summary("bounded", accel_max=11.0, accel_violations=0),
        summary("old", accel_max=216.0),
    ]
    page = html_parts.table_html(rows, html_report.compare_columns(rows), "summary")
    assert page.count("class=flag") == 1 and "216 &gt; limit</td>" in page and ">11</td>" in page
    md = markdown_table(rows)
    assert "| 216 > limit |" in md and "| 11 |" in md
    assert "| 216 |" in md  # an old summary: no limit known, no mark


def test_headers_carry_units():
    assert html_report.header("tip_rms_mm") == "tip rms [mm]"
    assert html_report.header("solve_us_median") == "solve us median"  # the unit is a suffix only
    assert html_report.header("runtime_us") == "runtime [us]"
    columns = html_report.compare_columns([summary("a", held_ticks=0)])
    assert ("held_ticks", "held ticks", "{}") in columns and (
        "tip_breach_s",
        "tip breach [s]",
        "{:.3f}",
    ) not in columns
    keys = [key for key, _, _ in columns]
    assert len(keys) == len(set(keys)) and "safe" in keys  # the table's own safety columns, once


def test_report_is_self_contained_and_complete(compared):
    page = (compared / "report.html").read_text()
    pngs = sorted(p.name for p in compared.glob("*.png"))
    assert "pareto.png" in pngs and len(pngs) >= 7
    assert page.count('src="data:image/png;base64,') == len(pngs)
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", page), (
        "the page must not load anything"
    )
    for backend in BACKENDS:
        assert f">{backend}</td>" in page
    environment = json.loads((compared / "environment.json").read_text())
    assert environment["packages"]["mujoco"] and environment["cpu_count"] >= 1
    assert environment["packages"]["mujoco"] in page and "tip RMS [mm]" in page


def test_report_command_renders_a_bench_like_and_a_generic_folder(tmp_path, compared):
    generic = tmp_path / "sweep"
    generic.mkdir()
    (generic / "summary.json").write_text(
        json.dumps([{"seed": 0, "tip_rms_mm": 0.5}, {"seed": 1, "tip_rms_mm": 0.7}])
    )
    shutil.copy(compared / "latency.png", generic / "extra.png")
    page = html_report.write_report(generic).read_text()
    assert (
        "tip rms [mm]" in page
        and page.count("data:image/png") == 1
        and "The paper's claims" not in page
    )
    with pytest.raises(ValueError, match="no summary table"):
        html_report.write_report(tmp_path)


# ---------------------------------------------------------------- in a browser


def chromium_driver(profile: Path, width: int = 1280, height: int = 1600):
    """A selenium driver of Debian's headless Chromium.

    Or ``pytest.skip``/``fail`` saying what is missing.
    """
    missing = [path for path in (CHROMIUM, CHROMEDRIVER) if not os.access(path, os.X_OK)]
    reason = (
        f"missing {', '.join(missing)} (apt-get install chromium chromium-driver)"
        if missing
        else None
    )
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        reason = "selenium is not installed (pip install selenium)"
    if reason:
        if os.environ.get("QPBENCH_REQUIRE_BROWSER") == "1":
            pytest.fail(f"QPBENCH_REQUIRE_BROWSER=1 but {reason}")
        pytest.skip(reason)
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}"):
        options.add_argument(flag)
    return webdriver.Chrome(options=options, service=Service(executable_path=CHROMEDRIVER))


def column(driver, table_id: str, index: int) -> list[str]:
    """The ``data-v`` values of a table column, in display order."""
    return driver.execute_script(
        "return Array.from(document.getElementById(arguments[0]).tBodies[0].rows)"
        ".map(r => r.cells[arguments[1]].dataset.v);",
        table_id,
        index,
    )


def test_report_in_headless_chromium(compared, tmp_path):
    driver = chromium_driver(tmp_path / "profile")
    try:
        driver.get((compared / "report.html").as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.complete, i.naturalWidth]);"
        )
        assert len(images) == len(list(compared.glob("*.png")))
        assert all(complete and width > 0 for complete, width in images), images
        headers = [th.text for th in driver.find_elements("css selector", "#summary thead th")]
        assert set(column(driver, "summary", 0)) == set(BACKENDS)
        solve = headers.index("solve med [us]")
        driver.find_elements("css selector", "#summary thead th")[solve].click()
        ascending = [float(v) for v in column(driver, "summary", solve)]
        assert ascending == sorted(ascending) and ascending[0] < ascending[-1]
        driver.find_elements("css selector", "#summary thead th")[solve].click()
        assert [float(v) for v in column(driver, "summary", solve)] == sorted(
            ascending, reverse=True
        )
        driver.find_elements("css selector", "#summary thead th")[0].click()
        assert column(driver, "summary", 0) == sorted(BACKENDS)
        assert driver.find_element("id", "claims").is_displayed()
    finally:
        driver.quit()


def screenshot(report: Path, png: Path, width: int = 1280, height: int = 1700) -> None:
    """Save the top ``width`` x ``height`` pixels of ``report`` as rendered by headless Chromium."""
    import tempfile

    with tempfile.TemporaryDirectory() as profile:
        driver = chromium_driver(Path(profile), width, height)
        try:
            driver.get(Path(report).resolve().as_uri())
            driver.save_screenshot(str(png))
        finally:
            driver.quit()


if __name__ == "__main__":  # python tests/integration/test_report_html.py REPORT.html OUT.png
    screenshot(Path(sys.argv[1]), Path(sys.argv[2]))
