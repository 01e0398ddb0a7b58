"""Calibration of the range model (eq. 1) from labelled ranges: estimates, standard errors,
bad input, and the ``slass calibrate`` command."""

from __future__ import annotations

import numpy as np
import pytest

from slass_cli.main import main
from slass_env import RangeModel, SLASSConfig, calibrate_range_model

TRUE = [RangeModel(0.0, 1.0, 0.1, 0.01), RangeModel(2.0, 0.9, 0.3, 0.01), RangeModel(-1.0, 1.1, 0.02, 0.05)]


@pytest.mark.parametrize("model", TRUE)
def test_recovers_the_parameters_within_their_standard_errors(model):
    rng = np.random.default_rng(7)
    r = rng.uniform(0.0, 150.0, 3000)
    fit = calibrate_range_model(r, model.sample(r, rng), variance_floor=model.variance_floor)
    for name in ("alpha0", "alpha", "sigma_z2"):
        est, se = getattr(fit.model, name), fit.stderr[name]
        assert 0 < se < 0.2 * max(abs(getattr(model, name)), 0.5), name  # informative at n = 3000
        assert abs(est - getattr(model, name)) < 4 * se, (name, est, se)
    cfg = eval(fit.config_line(), {"SLASSConfig": SLASSConfig})  # the printed line builds a config
    assert cfg.range_model == fit.model


def test_standard_errors_cover_the_truth_about_95_percent_of_the_time():
    model, rng, hits, n = TRUE[1], np.random.default_rng(11), 0, 120
    for _ in range(n):
        r = rng.uniform(1.0, 150.0, 150)
        fit = calibrate_range_model(r, model.sample(r, rng))
        hits += abs(fit.model.alpha - model.alpha) < 1.96 * fit.stderr["alpha"]
    assert 0.88 <= hits / n <= 0.995, hits / n


def test_the_maximum_is_a_maximum():
    rng = np.random.default_rng(3)
    r = rng.uniform(0.0, 150.0, 400)
    z = TRUE[0].sample(r, rng)
    fit = calibrate_range_model(r, z)
    for d in ([1e-2, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3], [-1e-2, 0, 0], [0, -1e-3, 0], [0, 0, -1e-3]):
        m = fit.model
        other = RangeModel(m.alpha0 + d[0], m.alpha + d[1], m.sigma_z2 + d[2], m.variance_floor)
        assert other.log_likelihood(z, r).sum() < fit.log_likelihood


@pytest.mark.parametrize(
    "distances, ranges, field",
    [
        ([1.0, 2.0], [1.0, 2.0], "at least 3"),
        ([1.0, np.nan, 3.0], [1.0, 2.0, 3.0], "distances must be finite"),
        ([1.0, 2.0, 3.0], [1.0, np.inf, 3.0], "ranges must be finite"),
        ([1.0, -2.0, 3.0], [1.0, 2.0, 3.0], "distances must be >= 0"),
        ([1.0, 2.0, 3.0], [1.0, 2.0], "ranges"),
        ([5.0, 5.0, 5.0], [5.0, 5.1, 4.9], "all be equal"),
        ("abc", [1.0, 2.0, 3.0], "distances"),
        ([1.0, 2.0, 3.0], [1 + 1j, 2.0, 3.0], "ranges must be real"),
        ([1.0, 2.0, 3.0], ["a", "b", "c"], "ranges must be real"),
        (np.linspace(0.01, 0.05, 50), np.linspace(0.01, 0.05, 50), "cannot be identified"),
    ],
)
def test_bad_labelled_data_is_refused_naming_it(distances, ranges, field):
    with pytest.raises(ValueError, match=field):
        calibrate_range_model(distances, ranges)


def test_variance_floor_must_be_a_positive_number():
    r = np.linspace(1, 100, 20)
    for bad in (True, 0.0, -1.0, float("nan"), "0.01"):
        with pytest.raises(ValueError, match="variance_floor"):
            calibrate_range_model(r, r, variance_floor=bad)
    z = TRUE[0].sample(r, np.random.default_rng(0))
    assert calibrate_range_model(r, z, variance_floor=np.float32(0.01)).num_points == 20


def test_slass_calibrate_prints_the_fit_and_the_config_line(tmp_path, capsys):
    rng = np.random.default_rng(0)
    r = rng.uniform(0, 150, 500)
    z = TRUE[1].sample(r, rng)
    path = tmp_path / "ranges.csv"
    path.write_text("distance,range\n" + "\n".join(f"{a},{b}" for a, b in zip(r, z, strict=True)))
    assert main(["calibrate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "alpha0" in out and "standard error" in out and "use: SLASSConfig(alpha0=" in out


@pytest.mark.parametrize(
    "content, message",
    [
        ("", "no data rows"),
        ("d,r\n1,2\n", "lacks the column"),
        ("distance,range\n1,x\n2,3\n4,5\n", "line 2"),
        ("distance,range\n1,1\n2,2\n", "at least 3"),
    ],
)
def test_slass_calibrate_bad_file_exits_2_with_a_usage_line(tmp_path, capsys, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(SystemExit) as e:
        main(["calibrate", str(path)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "usage:" in err and message in err


def test_slass_calibrate_missing_file_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["calibrate", str(tmp_path / "nope.csv")])
    assert e.value.code == 2 and "cannot read" in capsys.readouterr().err
