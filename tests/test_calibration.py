"""Calibration of the range model (eq. 1) from labelled ranges: estimates, standard errors,
bad input, and the ``slass calibrate`` command."""

from __future__ import annotations

import numpy as np
import pytest

from slass_env import RangeModel, SLASSConfig, calibrate_range_model
from slass_lab.cli.main import main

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


@pytest.mark.parametrize("seed", range(10))
def test_a_row_at_zero_does_not_throw_the_fit_off_its_maximum(seed):
    """200 good ranges and one of 0 m at 0 m: the fit is the likelihood's maximum (a search
    bracketed from residual / r once missed it by 5-150x), within a few % of the fit without it."""
    rng = np.random.default_rng(seed)
    truth = RangeModel(0.5, 1.02, 0.1, 0.01)
    r = rng.uniform(1, 150, 200)
    z = truth.sample(r, rng)
    clean = calibrate_range_model(r, z)
    fit = calibrate_range_model(np.append(r, 0.0), np.append(z, 0.0))
    assert fit.model.sigma_z2 == pytest.approx(clean.model.sigma_z2, rel=0.1)
    for s2 in np.geomspace(1e-4, 100, 61):  # no sigma_z2 (with its best alpha0, alpha) is more likely
        other = calibrate_range_model.__globals__["_wls"](np.append(r, 0.0), np.append(z, 0.0),
                                                          np.maximum(np.append(r, 0.0) * s2, 0.01))  # fmt: skip
        ll = -calibrate_range_model.__globals__["_neg_log_likelihood"](
            np.array([*other, s2]), np.append(r, 0.0), np.append(z, 0.0), 0.01
        )
        assert fit.log_likelihood >= ll - 1e-9


def test_ranges_beyond_the_models_lengths_and_a_huge_floor_say_what_is_wrong():
    r = np.linspace(1, 100, 50)
    with pytest.raises(ValueError, match="ranges must be at most 1e\\+07 m"):
        calibrate_range_model(r, r * 1e150)
    with pytest.raises(ValueError, match="distances must be at most"):
        calibrate_range_model(r * 1e150, r)
    with pytest.raises(ValueError, match="variance_floor must be at most"):
        calibrate_range_model(r, r, variance_floor=1e308)


@pytest.mark.parametrize(
    "content, message",
    [
        (b"distance,range\n1," + b"9" * 300_000 + b"\n2,2\n3,3\n", "not a CSV of labelled ranges"),
        (b"distance,range\n1,1\x00\n2,2\n3,3\n", "line 2"),
        (b"\xff\xfe\x00d", "not UTF-8"),
    ],
)
def test_slass_calibrate_refuses_what_csv_cannot_read(tmp_path, capsys, content, message):
    path = tmp_path / "bad.csv"
    path.write_bytes(content)
    with pytest.raises(SystemExit) as e:
        main(["calibrate", str(path)])
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_slass_calibrate_reads_a_bounded_amount_of_an_endless_file(capsys, monkeypatch):
    import slass_lab.cli.calibrate as cal

    monkeypatch.setattr(cal, "MAX_BYTES", 1 << 20)  # /dev/zero never ends: refused after the bound
    with pytest.raises(SystemExit) as e:
        main(["calibrate", "/dev/zero"])
    assert e.value.code == 2 and "larger than" in capsys.readouterr().err


def test_slass_calibrate_reads_excels_utf8_csv_with_a_byte_order_mark(tmp_path, capsys):
    rng = np.random.default_rng(1)
    r = rng.uniform(1, 150, 100)
    z = TRUE[0].sample(r, rng)
    path = tmp_path / "excel.csv"
    path.write_bytes(("\ufeffdistance,range\r\n" + "\r\n".join(f"{a},{b}" for a, b in zip(r, z))).encode())
    assert main(["calibrate", str(path)]) == 0 and "alpha0" in capsys.readouterr().out


def test_tiny_floors_and_distances_say_what_is_wrong_or_fit():
    rng = np.random.default_rng(3)
    r = rng.uniform(1, 150, 100)
    z = TRUE[0].sample(r, rng)
    for floor in (1e-300, 5e-324):
        with pytest.raises(ValueError, match="variance_floor must be at least"):
            calibrate_range_model(r, z, variance_floor=floor)
    fit = calibrate_range_model(np.append(r, 1e-320), np.append(z, 0.0))  # a row at (practically) 0 m
    assert fit.model.sigma_z2 == pytest.approx(calibrate_range_model(r, z).model.sigma_z2, rel=0.1)


def test_an_outlying_row_is_flagged_and_clean_data_is_not(tmp_path, capsys):
    """A fit is the likelihood's maximum with every row in, so one wild row (0 m measured as 3 m,
    weight 1 / floor) pulls it: such rows are named, in the result and by slass calibrate."""
    rng = np.random.default_rng(5)
    r = rng.uniform(1, 150, 200)
    z = TRUE[0].sample(r, rng)
    assert calibrate_range_model(r, z).outliers == ()
    fit = calibrate_range_model(np.append(r, 0.0), np.append(z, 3.0))
    assert fit.outliers == (200,)
    path = tmp_path / "ranges.csv"
    path.write_text("distance,range\n" + "\n".join(f"{a},{b}" for a, b in zip([*r, 0.0], [*z, 3.0])))
    assert main(["calibrate", str(path)]) == 0
    assert "1 row(s) lie more than 5 standard deviations from the fit (line(s) 202)" in capsys.readouterr().err
