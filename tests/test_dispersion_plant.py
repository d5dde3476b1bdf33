"""``run dispersion --plant paper|massive`` (issue 23): the option's plumbing, the massive rows' cases and
the bootstrap intervals the study reports beside n (no massive flight here: tests/test_dispersion.py
flies the massive rows)."""

import numpy as np
import pytest

from ocp.problems.monte_carlo import Dispersions, sample
from studies import load_all
from studies.dispersion import MASSIVE_SAMPLES, check_plant, study_cases
from studies.dispersion_statistics import bootstrap_intervals
from studies.runner.cli import main
from studies.runner.registry import STUDIES


def test_plant_massive_is_refused_by_a_study_that_flies_the_paper_plant_only(tmp_path, capsys):
    assert main(["run", "table1", "--plant", "massive", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--plant massive" in err[0] and "dispersion" in err[0], err
    assert not list(tmp_path.iterdir())


def test_dispersion_takes_both_plants_and_the_default_is_the_papers():
    load_all()
    assert STUDIES["dispersion"].plants == ("paper", "massive")
    assert all("paper" in st.plants for st in STUDIES.values())


def test_massive_cases_are_the_paper_lengths_with_the_first_rows_of_the_same_samples():
    """The massive rows fly the paper plant's cases at Table 1's lengths, MASSIVE_SAMPLES (>= 30: a
    statistic) of them, and a case's rows are the first rows of the paper plant's sample matrix."""
    paper, massive = study_cases("paper", False), study_cases("massive", False)
    assert len(paper) == 10 and len(massive) == 5 and MASSIVE_SAMPLES >= 30
    assert {c["lengths"] for c in massive} == {"paper"} and {c["plant"] for c in massive} == {"massive"}
    for p, m in zip(paper, massive):
        assert {k: v for k, v in m.items() if k not in ("plant", "samples")} == \
            {k: v for k, v in p.items() if k != "samples"}
        full = sample(p["samples"], p["seed"], p["case_index"], Dispersions(*p["sigmas"]))
        head = sample(m["samples"], m["seed"], m["case_index"], Dispersions(*m["sigmas"]))
        np.testing.assert_array_equal(head, full[:m["samples"]])
    quick = study_cases("massive", True)
    assert len(quick) == 1 and quick[0]["samples"] >= 30 and quick[0]["altitude_km"] == 400.0


def test_a_law_other_than_relay_is_refused_on_the_massive_plant():
    check_plant("massive", "relay")
    check_plant("paper", "two_stage")
    with pytest.raises(ValueError, match="--plant massive flies the relay law only"):
        check_plant("massive", "two_stage")


def test_bootstrap_intervals_cover_the_sample_statistics_and_the_truth():
    """Percentile bootstrap: each interval holds its sample statistic; for 400 normal samples of known
    sigma the sigma's interval holds the true one (seeded: deterministic); a no-entry sample (NaN) is
    outside the corridor; fewer than 30 entering samples give no interval."""
    g = np.random.default_rng(5).normal(-1.55, 0.04, 400)
    g[:8] = np.nan  # no entry
    ci = bootstrap_intervals(g, (-1.8, -1.3))
    ok = g[np.isfinite(g)]
    fraction = np.mean((g >= -1.8) & (g <= -1.3))
    assert ci["entry_angle_mean_ci_low_deg"] < ok.mean() < ci["entry_angle_mean_ci_high_deg"]
    assert ci["entry_angle_std_ci_low_deg"] < ok.std() < ci["entry_angle_std_ci_high_deg"]
    assert ci["entry_angle_std_ci_low_deg"] < 0.04 < ci["entry_angle_std_ci_high_deg"]
    assert ci["corridor_fraction_ci_low"] <= fraction <= ci["corridor_fraction_ci_high"] < 1.0
    # the mean's half-width is about 1.96 sigma / sqrt(n)
    half = 0.5 * (ci["entry_angle_mean_ci_high_deg"] - ci["entry_angle_mean_ci_low_deg"])
    assert half == pytest.approx(1.96 * 0.04 / np.sqrt(ok.size), rel=0.2)
    assert all(np.isnan(v) for v in bootstrap_intervals(g[:37], (-1.8, -1.3)).values())  # 29 enter


def test_run_dispersion_on_the_massive_plant_refuses_a_mission_whose_law_is_not_relay(tmp_path, capsys):
    assert main(["run", "dispersion", "--plant", "massive", "--mission", "yes2", "--quiet",
                 "--jobs", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "relay law only" in err[0] and "two_stage" in err[0], err
