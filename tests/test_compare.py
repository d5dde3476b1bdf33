"""studies.runner.compare: what counts as the same table (the check behind "every table unchanged")."""

import pandas as pd

from studies.runner.compare import main


def _folder(root, name, frame):
    (root / name / "study").mkdir(parents=True)
    frame.to_csv(root / name / "study" / "t.csv", index=False)
    return str(root / name)


def test_rounding_agrees_a_real_change_differs_and_timing_is_skipped(tmp_path):
    before = _folder(tmp_path, "a", pd.DataFrame({"x": [1.0, 0.0], "run_time_s": [1.0, 2.0]}))
    rounding = _folder(tmp_path, "b", pd.DataFrame({"x": [1.0 + 1e-12, 3e-13], "run_time_s": [9.0, 9.0]}))
    changed = _folder(tmp_path, "c", pd.DataFrame({"x": [1.0 + 1e-6, 0.0], "run_time_s": [1.0, 2.0]}))
    assert main([before, rounding]) == 0  # 1e-12 relative, 3e-13 absolute on a zero; the timings skipped
    assert main([before, changed]) == 1
    assert main([before, rounding, "--atol", "0"]) == 1  # 3e-13 against 0 is a relative difference of 1
