"""The Result of a flight, and writing it to a folder atomically.

A Result holds named arrays (one row per plant step) and the metrics computed from them;
plots, writers and metrics read it, none of them sits inside the loop.
"""

from __future__ import annotations

import glob
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc.model import INPUT_NAMES, STATE_NAMES
from quadsmc.scenario import Scenario

# Column names of each recorded array, for the CSV and for readers.
COLUMNS: dict[str, tuple[str, ...]] = {
    "t": ("t",),
    "X": STATE_NAMES,
    "X_hat": tuple(f"{n}_hat" for n in STATE_NAMES),
    "reference": tuple(f"{n}_ref" for n in STATE_NAMES),
    "U_cmd": tuple(f"{n}_cmd" for n in INPUT_NAMES),
    "U": INPUT_NAMES,
    "rotor_speeds": ("w1", "w2", "w3", "w4"),
    "S": ("S_x", "S_y", "S_z", "S_psi", "S_theta", "S_phi"),
    "disturbance": ("d_x", "d_y", "d_z", "d_psi", "d_theta", "d_phi"),
    "saturated": ("saturated",),
    "limited": ("limited",),
    "P_diag": tuple(f"P_{n}" for n in STATE_NAMES),
    "nis": ("nis",),
    "nees": ("nees",),
    "rejected": ("rejected",),
    "d_hat": ("dhat_x", "dhat_y", "dhat_z", "dhat_psi", "dhat_theta", "dhat_phi"),
    # the IMU sample over [t, t + imu.every dt), body axes: specific force, then body rates
    "imu": ("imu_fx", "imu_fy", "imu_fz", "imu_wx", "imu_wy", "imu_wz"),
}


@dataclass(frozen=True)
class Result:
    """One flight: time series (row n at t = n dt) and its metrics."""

    scenario: Scenario
    arrays: dict[str, np.ndarray]
    metrics: dict[str, Any] = field(default_factory=dict)
    engine: str = "python"  # what flew it: python, generated, or generic (the compiled loop.py)

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def summary(self) -> str:
        """A few lines for a terminal."""
        m = self.metrics
        keys = [k for k in m if isinstance(m[k], int | float) and not isinstance(m[k], bool)]
        return "\n".join(f"{k:40s} {m[k]:.6g}" for k in keys)


def _columns(name: str, arr: np.ndarray) -> tuple[str, ...]:
    cols = COLUMNS.get(name)
    width = 1 if arr.ndim == 1 else arr.shape[1]
    if cols is None or len(cols) != width:
        cols = (name,) if width == 1 else tuple(f"{name}_{i}" for i in range(width))
    return cols


def table(result: Result) -> tuple[list[str], list[np.ndarray]]:
    """The per-step arrays as named columns (COLUMNS' names), in the Result's order: what the
    CSV and Parquet files hold."""
    n = result.arrays["t"].shape[0]
    names: list[str] = []
    cols: list[np.ndarray] = []
    for name, a in result.arrays.items():
        if a.shape[0] != n:
            continue
        block = a.reshape(n, -1)
        names.extend(_columns(name, a))
        cols.extend(block[:, j] for j in range(block.shape[1]))
    return names, cols


def write_npz(result: Result, path: Path) -> None:
    """Every array under its name (uncompressed: the flight's floats do not compress much, and
    deflating them took 50 times longer than writing them)."""
    np.savez(path, **result.arrays)


def write_csv(result: Result, path: Path) -> None:
    """One header row of column names, then one row per plant step; floats printed so that
    they read back exactly, booleans as 0/1 (pyarrow's writer when it is installed, else
    numpy's, about 4 times slower)."""
    names, cols = table(result)
    try:
        import pyarrow as pa
        import pyarrow.csv as pcsv
    except ImportError:
        fmt = ["%d" if c.dtype == bool else "%.17g" for c in cols]
        np.savetxt(path, np.column_stack([c.astype(float) for c in cols]), fmt=fmt, delimiter=",",
                   header=",".join(names), comments="")
        return
    arrays = [pa.array(c.astype(np.int8) if c.dtype == bool else c) for c in cols]
    with open(path, "wb") as fh:  # the header unquoted, as numpy's
        fh.write((",".join(names) + "\n").encode())
        pcsv.write_csv(pa.Table.from_arrays(arrays, names=names), fh,
                       pcsv.WriteOptions(include_header=False, quoting_style="none"))


def write_parquet(result: Result, path: Path) -> None:
    """The CSV's columns as a Parquet table (booleans stay boolean); needs pyarrow."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    names, cols = table(result)
    pq.write_table(pa.Table.from_arrays([pa.array(c) for c in cols], names=names), str(path))


def write_mat(result: Result, path: Path) -> None:
    """A MATLAB file: each array under its name (X is n-by-12 in eq. 12's order), `columns` (a
    struct of each array's column names) and `metrics` (a struct; null metrics are NaN)."""
    from scipy.io import savemat

    columns = {name: np.array(_columns(name, a), dtype=object) for name, a in result.arrays.items()}
    metrics = {k: (np.nan if v is None else v) for k, v in json_safe(result.metrics).items()
               if isinstance(v, int | float | str | bool) or v is None}
    savemat(path, {**result.arrays, "columns": columns, "metrics": metrics},
            do_compression=False, oned_as="column")


WRITERS: dict[str, tuple[str, Callable[[Result, Path], None]]] = {
    "npz": ("timeseries.npz", write_npz),
    "csv": ("timeseries.csv", write_csv),
    "mat": ("timeseries.mat", write_mat),
    "parquet": ("timeseries.parquet", write_parquet),
}
FORMATS = tuple(WRITERS)


def parse_choices(text: str, allowed: tuple[str, ...], option: str) -> tuple[str, ...]:
    """'a, b,a' -> ('a', 'b'), each one of `allowed`; OutError (a ValueError) naming `option`
    and what it allows otherwise."""
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names or any(n not in allowed for n in names):
        raise OutError(f"{option}: expected a comma-separated list of {', '.join(allowed)}, "
                       f"got {text!r}")
    return names


def parse_formats(text: str) -> tuple[str, ...]:
    """`--format npz,csv,mat,parquet` as a tuple, checked: unknown names, and parquet without
    pyarrow, raise OutError naming what is allowed (before anything is flown)."""
    names = parse_choices(text, FORMATS, "--format")
    if "parquet" in names:
        import importlib.util

        if importlib.util.find_spec("pyarrow") is None:
            raise OutError("--format parquet: needs pyarrow (pip install 'quadsmc[parquet]')")
    return names


def json_safe(v: Any) -> Any:
    """Metrics as strict JSON: NaN and infinities become null."""
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_safe(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


MARKER = ".quadsmc"  # written into every results folder: what quadsmc may replace


class OutError(ValueError):
    """An --out path quadsmc will not write to; one line naming it and what to do."""


def is_results_folder(path: Path) -> bool:
    """Whether `path` is a folder quadsmc wrote: it holds the marker, or (folders written before
    the marker existed) a scenario.toml beside a metrics.json or summary.json."""
    path = Path(path)
    if (path / MARKER).is_file():
        return True
    return (path / "scenario.toml").is_file() and any(
        (path / f).is_file() for f in ("metrics.json", "summary.json"))


def check_out(out: Path, force: bool = False) -> Path:
    """Refuse, before anything is flown, an --out that quadsmc must not replace or cannot write.

    A file is refused; so is the current folder or one of its ancestors, and a non-empty folder
    quadsmc did not write unless `force`. The nearest existing ancestor must be writable.
    Returns the absolute path.
    """
    out = Path(out)
    try:
        target = out.resolve()
        cwd = Path.cwd().resolve()
    except (OSError, RuntimeError) as exc:
        raise OutError(f"--out {out}: not a usable path ({exc})") from None
    if len(target.name) > 200:
        raise OutError(f"--out {out}: a folder name of at most 200 characters, please")
    if target == cwd or target in cwd.parents or target == Path(target.anchor):
        raise OutError(f"--out {out}: this is the current folder or one that holds it; "
                       "name a folder for the results, e.g. results/NAME")
    if target.exists() or target.is_symlink():
        if not target.is_dir():
            raise OutError(f"--out {out}: is a file, not a results folder; choose another path")
        if not force and any(target.iterdir()) and not is_results_folder(target):
            raise OutError(f"--out {out}: a non-empty folder that quadsmc did not write; choose "
                           "another path, or pass --force to replace it")
    base = target.parent
    while not base.exists():
        base = base.parent
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):  # also where a replace happens
        raise OutError(f"--out {out}: cannot write in {base}")
    return target


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale(parent: Path, name: str) -> None:
    """Temporary folders of this name whose writer is gone (killed mid-write)."""
    for tmp in parent.glob(f".{glob.escape(name)}.*.tmp"):
        parts = tmp.name[len(name) + 2:].split(".")
        if parts and parts[0].isdigit() and not _pid_alive(int(parts[0])) and tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)


def write_folder_atomically(out: Path, fill: Callable[[Path], None]) -> Path:
    """Let `fill` write into a temporary folder beside `out`, then rename it into place.

    A reader never sees a half-written folder, and a failure (or Ctrl-C) leaves none behind;
    an existing `out` is replaced only once the new one is complete. The folder gets the
    marker that lets a later run replace it (`check_out`); temporary folders left by a killed
    writer are removed.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale(out.parent, out.name)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.{os.getpid()}.", suffix=".tmp", dir=out.parent))
    try:
        (tmp / MARKER).write_text("a quadsmc results folder: quadsmc may replace it\n")
        fill(tmp)
        if out.exists():
            old = out.with_name(f".{out.name}.{os.getpid()}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def write_results(result: Result, out: Path, extra: Callable[[Path], None] | None = None,
                  formats: tuple[str, ...] = ("npz",)) -> Path:
    """Write metrics.json, scenario.toml, the time series in each of `formats` (FORMATS:
    timeseries.npz, .csv, .mat, .parquet) and `extra(folder)`, atomically."""
    unknown = [f for f in formats if f not in WRITERS]
    if unknown:
        raise ValueError(f"formats: expected some of {', '.join(FORMATS)}, got {unknown}")

    def fill(tmp: Path) -> None:
        (tmp / "metrics.json").write_text(
            json.dumps(json_safe(result.metrics), indent=2, sort_keys=True, allow_nan=False) + "\n")
        for f in formats:
            name, writer = WRITERS[f]
            writer(result, tmp / name)
        (tmp / "scenario.toml").write_text(result.scenario.to_toml())
        if extra is not None:
            extra(tmp)

    return write_folder_atomically(out, fill)
