"""``slass calibrate FILE.csv``: fit the range model of eq. (1) to labelled ranges."""

from __future__ import annotations

import argparse
import csv
import io
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="fit alpha0, alpha, sigma_z2 of the range model to labelled ranges",
        description="Maximum-likelihood fit of z ~ N(alpha0 + alpha r, max(r sigma_z2, floor)) to a "
        "CSV of true distances and measured ranges (columns 'distance' and 'range').",
    )
    p.add_argument("file", help="CSV file with a header naming the columns 'distance' and 'range'")
    p.add_argument("--variance-floor", type=float, default=0.01, help="the model's variance floor (m^2), held fixed")
    p.set_defaults(handler=lambda args: cmd_calibrate(args, p))


#: The largest CSV ``slass calibrate`` reads (a labelled range is a few dozen bytes).
MAX_BYTES = 16 * 2**20


def read_labelled_ranges(path: Path) -> tuple[list[float], list[float]]:
    """The ``distance`` and ``range`` columns of a CSV file (``ValueError`` saying what is wrong).

    UTF-8, with or without a byte-order mark (Excel's "CSV UTF-8"); at most :data:`MAX_BYTES`
    are read, so an endless file (``/dev/zero``) is refused, not read forever."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_BYTES + 1)
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
    if len(data) > MAX_BYTES:
        raise ValueError(f"{path} is larger than {MAX_BYTES // 2**20} MiB: not a file of labelled ranges")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ValueError(f"cannot read {path}: not UTF-8 text ({e})") from None
    reader = csv.reader(io.StringIO(text))  # row by row: a large file's rows are never all held as dicts
    r: list[float] = []
    z: list[float] = []
    try:
        header = next(reader, None)
        columns = {c.strip().lower(): i for i, c in enumerate(header or [])}
        missing = [c for c in ("distance", "range") if c not in columns]
        if header is not None and missing:
            raise ValueError(f"{path} lacks the column(s) {missing}; it has {sorted(columns)}")
        for row in reader:
            if not row:
                continue
            try:
                r.append(float(row[columns["distance"]]))
                z.append(float(row[columns["range"]]))
            except (IndexError, ValueError):
                line = reader.line_num
                raise ValueError(f"{path}, line {line}: distance and range must be numbers, got {row}") from None
    except csv.Error as e:  # a field beyond csv's limit, a NUL byte, ...
        raise ValueError(f"{path} is not a CSV of labelled ranges: {e}") from None
    if not r:
        raise ValueError(f"{path} has no data rows (a header naming 'distance' and 'range', then one row per range)")
    return r, z


def cmd_calibrate(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from slass_env.model.calibration import calibrate_range_model

    try:
        r, z = read_labelled_ranges(Path(args.file))
        fit = calibrate_range_model(r, z, variance_floor=args.variance_floor)
    except ValueError as e:
        parser.error(str(e))
    m, se = fit.model, fit.stderr
    print(f"range model fitted to {fit.num_points} labelled ranges (maximum likelihood, floor {m.variance_floor} m^2):")
    for name in ("alpha0", "alpha", "sigma_z2"):
        print(f"  {name:<9} = {getattr(m, name):.6g}  (standard error {se[name]:.3g})")
    print(f"  log-likelihood = {fit.log_likelihood:.6g}")
    if fit.outliers:
        lines = ", ".join(str(i + 2) for i in fit.outliers[:10]) + (", ..." if len(fit.outliers) > 10 else "")
        print(
            f"warning: {len(fit.outliers)} row(s) lie more than 5 standard deviations from the fit (line(s) {lines}); "
            "each pulls the fit: check them, or leave them out",
            file=sys.stderr,
        )
    print(f"use: {fit.config_line()}")
    return 0
