"""What ``studies all --quick`` exports: every .tex compiles with pdflatex, index.html renders in a
real (headless) browser with the summary table and every figure inline, index.md leads with the
summary, every README has its column glossary."""

import json
import os
import re
import sqlite3
import subprocess
import sys
import time
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from tools import compile_tex, program

from models.scenario import Scenario
from studies import load_all
from studies.runner.registry import STUDIES

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    run = subprocess.run([sys.executable, "-m", "studies", "all", "--quick", "--quiet", "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=900,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    assert run.returncode == 0, run.stderr[-3000:]
    return out


def test_every_tex_table_compiles_and_fits_the_page(results, tmp_path):
    tex = sorted(results.glob("*/*.tex"))
    load_all()
    assert {p.parent.name for p in tex} >= {n for n in STUDIES if n != "fits"} and len(tex) >= 20
    for path in tex:
        text = path.read_text()
        assert r"\caption{" in text and r"\label{tab:" in text and r"\toprule" in text, path.name
        floats = text.count(r"\begin{table}") + text.count(r"\begin{sidewaystable}")
        assert floats + text.count(r"\begin{longtable}") >= 1 and floats <= 1, f"{path.name}: {floats} floats"
        assert text.count(r"\caption{") == 1 and "Table 1: Table" not in text, path.name
        compile_tex(path, tmp_path)  # fails on an error, 'Float too large' or an overfull box over 1 pt


def test_every_figure_has_a_sentence_for_caption_and_no_code_name_on_an_axis(results):
    """Axis labels come from the column declarations (symbol and unit) or words, never identifiers
    such as ``duration_5`` (studies.runner.plotting.bare_identifiers); every caption is a sentence."""
    load_all()
    for name in STUDIES:
        figures = json.loads((results / name / "manifest.json").read_text())["figures"]
        for fig in figures:
            assert not fig["bare_identifiers"], f"{name}/{fig['name']}: {fig['bare_identifiers']}"
            text = fig["caption"]
            assert text[:1].isupper() and text.endswith(".") and len(text.split()) >= 4, (name, text)


def _histories(results, name: str):
    """(case record, {part: table}) of every case of study ``name`` that wrote time histories; each
    manifest entry's units name exactly its table's columns, with ``t_s`` in s and increasing."""
    import pandas as pd

    manifest = json.loads((results / name / "manifest.json").read_text())
    assert manifest["timeseries"], f"{name}: no time history written"
    found = []
    for case in manifest["cases"]:
        files = case.get("timeseries") if isinstance(case, dict) else None
        if files:
            found.append((case, {part: pd.read_parquet(results / name / f) for part, f in files.items()}))
    assert sum(len(t) for _, t in found) == len(manifest["timeseries"]), f"{name}: unnamed histories"
    for entry in manifest["timeseries"]:
        table = pd.read_parquet(results / name / entry["parquet"])
        assert set(entry["units"]) == set(table.columns) and entry["units"]["t_s"] == "s", name
        assert (table.t_s.diff().dropna() > 0).all(), f"{name}/{entry['parquet']}: t_s not increasing"
    return found


def test_landing_writes_each_landed_case_deployment_then_descent_to_the_landing_point(results):
    """Each landed case: the deployment (relay law, to the cut) and the nominal descent from that cut:
    it starts where the deployment ends (the cut time), the heat load only grows, it ends within 1 km of
    the ground and within 2 km of the case's landing point (the last sample is at most 20 steps of the
    march, about 200 m of the parachute's fall, before the ground)."""
    found = _histories(results, "landing")
    landed = [c for c in json.loads((results / "landing" / "manifest.json").read_text())["cases"]
              if c.get("status") == "converged"]
    assert len(found) == len(landed) >= 1
    for case, tables in found:
        deploy, descent = tables["deployment"], tables["descent"]
        nominal = case["nominal"]
        assert deploy.t_s.iloc[-1] == pytest.approx(nominal["cut_time_s"], rel=1e-9)
        assert descent.t_s.iloc[0] == pytest.approx(nominal["cut_time_s"], rel=1e-9)
        assert (descent.heat_load_J_m2.diff().dropna() >= 0).all()
        assert 0 <= descent.altitude_m.iloc[-1] < 1000.0 and descent.altitude_m.iloc[0] > 100e3
        lat, lon = (np.radians(descent[c].iloc[-1]) for c in ("latitude_deg", "longitude_deg"))
        lat0, lon0 = np.radians(nominal["latitude_deg"]), np.radians(nominal["longitude_deg"])
        miss_km = 6371.0 * np.arccos(min(1.0, np.sin(lat) * np.sin(lat0)
                                         + np.cos(lat) * np.cos(lat0) * np.cos(lon - lon0)))
        assert miss_km < 2.0, (case["altitude_km"], miss_km)


def test_fidelity_writes_each_converged_flight_locked_at_its_length_and_cut_at_the_vertical(results):
    """Each converged massive flight: the lock flag goes 0 -> 1 once; the line out of the deployer at
    the last row is the flight's lock length and the base-capsule chord no longer than it stretched by
    1 % (T / EA is below 1e-3 here); the last row is at the cut, the chord at the local vertical
    (|theta| < 0.01 rad: one step from the sign change)."""
    found = _histories(results, "fidelity")
    assert len(found) >= 5
    for case, tables in found:
        flight = tables["flight"]
        assert (flight.locked.diff().dropna() >= 0).all() and flight.locked.iloc[-1] == 1.0, case["row"]
        assert flight.deployed_length_m.iloc[-1] == pytest.approx(case["lock_length_m"], rel=1e-9)
        assert (flight.chord_m <= 1.01 * flight.deployed_length_m).all(), case["row"]
        assert abs(flight.theta_rad.iloc[-1]) < 0.01, (case["row"], flight.theta_rad.iloc[-1])
        assert flight.t_s.iloc[-1] == pytest.approx(case["cut_time_s"], abs=case["step_s"])  # the cut's step


def test_lowthrust_spirals_write_a_decimated_history_that_burns_at_the_constant_thrust_rate(results):
    """Each spiral that reached the target: at most SPIRAL_ROWS + 1 rows from t = 0 to the stop, the
    semi-major axis at the target at the end, and the mass fraction the constant thrust's
    m/m0 = 1 - n t / I (n = F / (m0 g0), I the specific impulse in s: the thrust never throttles)."""
    from models.constants import R_GEO
    from studies.lowthrust_studies import SPIRAL_ROWS

    for name in ("lowthrust_estimates", "lowthrust_accuracy"):
        found = _histories(results, name)
        converged = [c for c in json.loads((results / name / "manifest.json").read_text())["cases"]
                     if c.get("status") == "converged"]
        assert len(found) == len(converged) >= 1, name
        for case, tables in found:
            spiral = tables["table"]
            assert len(spiral) <= SPIRAL_ROWS + 1 and spiral.t_s.iloc[0] == 0.0, name
            assert spiral.semi_major_axis_m.iloc[-1] == pytest.approx(R_GEO, rel=1e-9), name
            expected = 1 - case["thrust_to_weight"] * spiral.t_s / case["isp_s"]
            assert np.allclose(spiral.mass_fraction, expected, rtol=1e-9, atol=1e-12), name


def test_the_time_history_csv_writer_writes_what_pandas_writes(tmp_path):
    """studies.runner.timeseries.write_csv (the fast writer of the time histories) gives the bytes of
    ``DataFrame.to_csv(index=False)``: shortest round-trip floats, NaN and None empty, integers, booleans,
    text quoted only where it holds a comma or a quote."""
    import pandas as pd

    from studies.runner.timeseries import write_csv

    rng = np.random.default_rng(1)
    columns = {"t_s": np.r_[0.0, 1e-300, 1e16, -2.5e-7, np.nan, rng.normal(size=5) * 1e5],
               "k": np.arange(10), "flag": np.arange(10) % 3 == 0,
               "phase": np.array(["deployment", "swing", 'a "b"', "c,d", None, *"xyzwv"], dtype=object)}
    write_csv(tmp_path / "fast.csv", columns)
    pd.DataFrame(columns).to_csv(tmp_path / "pandas.csv", index=False)
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()


def test_a_rewrite_links_the_unchanged_time_histories_and_writes_the_changed_one(tmp_path):
    """Writing a study folder again (a replot) hard-links each time history whose digest is unchanged
    from the previous folder (the same inode: not written again) and writes a changed one anew."""
    import pandas as pd

    from studies.runner.output import write_study
    from studies.runner.registry import Study, StudyOutput

    t = np.linspace(0.0, 10.0, 11)

    def record(r0):
        series = {"columns": {"t_s": t.tolist(), "r_m": (r0 + t).tolist()}, "units": {"t_s": "s", "r_m": "m"}}
        return {"status": "converged", "timeseries": series}

    st = Study("alpha", "title", "source", lambda ctx: None)
    table = pd.DataFrame({"altitude_km": [400.0], "status": ["converged"]})
    meta = {"title": "t", "reproduces": "r", "scenario": Scenario().to_dict()}
    write_study(tmp_path, st, StudyOutput(tables={"a": table}, cases=[record(3000.0), record(4000.0)]), meta)
    folder = tmp_path / "alpha" / "timeseries"
    inodes = {p.name: p.stat().st_ino for p in folder.iterdir()}
    write_study(tmp_path, st, StudyOutput(tables={"a": table}, cases=[record(3000.0), record(5000.0)]), meta)
    after = {p.name: p.stat().st_ino for p in folder.iterdir()}
    assert all(after[f"case_000.{x}"] == inodes[f"case_000.{x}"] for x in ("parquet", "csv"))
    assert after["case_001.parquet"] != inodes["case_001.parquet"]
    assert pd.read_parquet(folder / "case_001.parquet").r_m.iloc[0] == 5000.0
    assert pd.read_csv(folder / "case_001.csv").r_m.iloc[0] == 5000.0


def test_save_draws_each_file_once_and_crops_both_to_the_same_tight_box(tmp_path, monkeypatch):
    """studies.runner.plotting.save: one draw for the PNG (the constrained layout included) and one for
    the PDF, never a layout pass of savefig's own; the PNG (at the style's dpi) and the PDF page are the
    same padded tight box, within a pixel."""
    import matplotlib
    from matplotlib.figure import Figure
    from PIL import Image

    from studies.runner.plotting import figure, save

    draws = []
    real = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, renderer: draws.append(renderer) or real(self, renderer))
    fig, ax = figure()
    ax.plot([0.0, 1.0], [0.0, 2.0], label="a line")
    ax.set(xlabel=r"$\theta_K$ (deg)", ylabel=r"$T_2$ (N)", title="A title")
    ax.legend()
    assert save(fig, tmp_path / "f") == ["f.png", "f.pdf"]
    assert len(draws) == 2
    dpi = matplotlib.rcParams["savefig.dpi"]
    width_px, height_px = Image.open(tmp_path / "f.png").size
    page = re.search(rb"/MediaBox \[ *0 0 ([0-9.]+) ([0-9.]+) *\]", (tmp_path / "f.pdf").read_bytes())
    width_pt, height_pt = float(page.group(1)), float(page.group(2))
    assert abs(width_px / dpi - width_pt / 72) < 1.5 / dpi, (width_px, width_pt)
    assert abs(height_px / dpi - height_pt / 72) < 1.5 / dpi, (height_px, height_pt)
    assert width_pt / 72 < 3.5 + 2 * matplotlib.rcParams["savefig.pad_inches"]


def test_index_md_opens_with_the_summary_table_table1_first(results):
    text = (results / "index.md").read_text()
    head = text.split("\n## ", 1)[0]
    rows = re.findall(r"^\| \[([a-z_0-9]+)\]", head, flags=re.M)
    load_all()
    assert rows[:2] == ["table1", "calibration"] and set(rows) == set(STUDIES)
    assert "| study | reproduces | verdict | key numbers (paper) |" in head


def test_every_readme_has_a_generated_glossary_and_the_scenario_line(results):
    for readme in results.glob("*/README.md"):
        text = readme.read_text()
        assert "Scenario: default (no key overridden)." in text, readme
        assert "## Columns" in text and "| `status` | - |" in text, readme


class _Dom(HTMLParser):
    def __init__(self):
        super().__init__()
        self.summary_rows, self.images, self._in_summary = 0, [], False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table" and attrs.get("id") == "summary":
            self._in_summary = True
        elif tag == "tr" and self._in_summary:
            self.summary_rows += 1
        elif tag == "img":
            self.images.append(attrs.get("src", ""))

    def handle_endtag(self, tag):
        if tag == "table":
            self._in_summary = False


def test_index_html_renders_in_a_headless_browser_with_figures_inline(results, tmp_path):
    browser = program("chromium", "chromium-browser", "google-chrome")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--no-first-run",
             f"--user-data-dir={tmp_path / 'profile'}"]
    page = (results / "index.html").as_uri()
    dom = subprocess.run([browser, *flags, "--dump-dom", page], capture_output=True, text=True, timeout=180)
    assert dom.returncode == 0 and "</html>" in dom.stdout, dom.stderr[-2000:]
    parsed = _Dom()
    parsed.feed(dom.stdout)
    load_all()
    pngs = sum(f.endswith(".png") for m in results.glob("*/manifest.json")
               for f in json.loads(m.read_text())["files"])
    assert parsed.summary_rows == len(STUDIES) + 1  # header row + one per study
    assert len(parsed.images) == pngs > 0
    assert all(s.startswith("data:image/png;base64,") for s in parsed.images)
    shot = tmp_path / "index.png"
    subprocess.run([browser, *flags, "--window-size=1280,2000", f"--screenshot={shot}", page],
                   capture_output=True, timeout=180, cwd=tmp_path)
    assert shot.exists() and shot.stat().st_size > 10_000  # a rendered page, not a blank one


def test_every_column_of_every_study_is_declared(results):
    """Every CSV column of every study has a declaration (glossary and README agree with the CSV)."""
    import studies.runner.columns  # noqa: F401  (the declarations)
    from studies.runner.registry import COLUMNS

    load_all()
    for name in STUDIES:
        glossary = (results / name / "README.md").read_text().split("## Columns", 1)[1]
        undeclared = [line.split("`")[1] for line in glossary.splitlines() if "not declared" in line]
        assert not undeclared, (f"{name}: columns without a declaration in studies/runner/columns.py: "
                                f"{undeclared}")
        for csv in (results / name).glob("*.csv"):
            header = csv.read_text().splitlines()[0].split(",")
            assert set(header) <= set(COLUMNS), f"{csv.name}: {sorted(set(header) - set(COLUMNS))}"


def test_a_column_with_a_unit_says_it_in_its_name():
    """A declared column with a unit ends in a unit suffix; a '%' column in _pct (not a fraction)."""
    import studies.runner.columns  # noqa: F401
    from studies.runner.registry import COLUMNS

    for col in COLUMNS.values():
        if col.unit == "%":
            assert col.name.endswith("_pct"), col.name
        elif col.unit:
            assert "_" + col.unit.replace("/", "_").split("_")[-1] in col.name, col.name


def test_every_study_writes_a_complete_folder_and_a_rerun_reuses_the_store(results):
    """Every registered study runs headless on its small grid and writes a complete folder; a second
    run reuses the stored cases (same records, no new rows in the store)."""
    load_all()
    for name in STUDIES:
        folder = results / name
        manifest = json.loads((folder / "manifest.json").read_text())
        assert manifest["study"] == name and manifest["scenario"] == Scenario().to_dict()
        for f in manifest["files"]:
            assert (folder / f).exists(), f"{name}: {f} listed but missing"
        assert any(f.endswith(".csv") for f in manifest["files"]), f"{name} wrote no table"
    assert (results / "index.md").exists()

    def stored():
        with sqlite3.connect(results / ".cases.sqlite") as db:
            return db.execute("SELECT COUNT(*) FROM cases").fetchone()[0]

    before, first = stored(), json.loads((results / "table1" / "manifest.json").read_text())["cases"]
    again = subprocess.run([sys.executable, "-m", "studies", "run", "table1", "--quick", "--quiet", "--out",
                            str(results)], cwd=ROOT, capture_output=True, text=True, timeout=600,
                           env={**os.environ, "MPLBACKEND": "Agg"})
    assert again.returncode == 0, again.stderr[-2000:]
    assert stored() == before
    assert json.loads((results / "table1" / "manifest.json").read_text())["cases"] == first


def test_replot_of_everything_redraws_from_the_store_alone(results):
    """``all --replot`` computes no case (a case to compute would end it with status 3) and rewrites
    every folder, each study in a writer process; its wall time is printed (target: 15 s on 2 cores)."""
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "studies", "all", "--quick", "--quiet", "--replot",
                          "--jobs", "2", "--out", str(results)], cwd=ROOT, capture_output=True, text=True,
                         timeout=600, env={**os.environ, "MPLBACKEND": "Agg"})
    assert run.returncode == 0, run.stderr[-2000:]
    print(f"replot of every study: {time.perf_counter() - start:.1f} s")
    load_all()
    assert all((results / name / "manifest.json").exists() for name in STUDIES)


SERIES_STUDIES = ("table1", "circular_sweep", "fits", "elliptic_sma", "elliptic_anomaly", "elastic_effect",
                  "dispersion")
"""Studies whose cases are relay solutions: each converged case writes its time history."""


def test_relay_studies_write_each_converged_case_time_history_and_it_holds_the_law(results):
    """Every converged relay case of these studies has a Parquet time history named in the manifest:
    ``t_s`` increasing, the tension switching once (T1 to T2), no payout after the lock, the length at
    the lock equal to the case's L; every history written is named by its case."""
    import pandas as pd

    for name in SERIES_STUDIES:
        manifest = json.loads((results / name / "manifest.json").read_text())
        entries = manifest["timeseries"]
        assert entries, f"{name}: no time history written"
        for entry in entries:
            table = pd.read_parquet(results / name / entry["parquet"])
            assert set(entry["units"]) == set(table.columns) and entry["units"]["t_s"] == "s", name
            assert (table.t_s.diff().dropna() >= 0).all(), f"{name}/{entry['parquet']}: t_s decreases"
            swing = table[table.phase == "swing"]
            assert swing.V_r_m_s.abs().max() < 1e-9, f"{name}: the tether pays out after the lock"
            deploy = table[table.phase == "deployment"]
            switches = int((deploy.T_N.diff().dropna().abs() > 1e-12).sum())  # T1 -> T2 once (relay)
            assert switches <= 1, f"{name}/{entry['parquet']}: the tension changes {switches} times"
        n_series = 0
        for case in manifest["cases"]:
            files = case.get("timeseries") if isinstance(case, dict) else None
            for part, file in (files or {}).items():  # the length at the lock is the case's L
                record = case.get(part, case) if part in ("at_L", "design", "rigid", "elastic") else case
                table = pd.read_parquet(results / name / file)
                length = record.get("length_m", case.get("length_m"))
                lock = table[table.phase == "swing"].r_m.iloc[0]
                assert abs(lock - length) < 1e-6 * length, (name, file, lock, length)
                n_series += 1
        assert n_series == len(entries), f"{name}: {n_series} named in cases, {len(entries)} written"


def test_free_optimum_studies_write_each_optimum_with_its_costates(results):
    """relay_vs_optimal, mesh_convergence and tension_capacity: each converged optimum's history has the
    five costates, a tension within [T1, Tmax] of its case and the length L at its end."""
    import pandas as pd

    scenario = Scenario()
    for name in ("relay_vs_optimal", "mesh_convergence", "tension_capacity"):
        manifest = json.loads((results / name / "manifest.json").read_text())
        n = 0
        for case in manifest["cases"]:
            file = (case.get("timeseries") or {}).get("optimal") if isinstance(case, dict) else None
            if file is None:
                continue
            table = pd.read_parquet(results / name / file)
            costates = {"psi_theta", "psi_V_theta_s", "psi_r_per_m", "psi_V_r_s_per_m", "psi_nu"}
            assert costates <= set(table), name
            tmax = case.get("tmax_N")
            assert table.T_N.min() >= scenario.T1_N - 1e-6
            assert tmax is None or table.T_N.max() <= tmax + 1e-6, (name, file)
            assert table.r_m.iloc[-1] == pytest.approx(case.get("length_m", 31200.0), rel=1e-6), (name, file)
            n += 1
        assert n >= 1, f"{name}: no optimum's history"
