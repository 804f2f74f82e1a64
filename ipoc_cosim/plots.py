"""The paper's figures 2–6 from logged runs: cart position, cart velocity, angle, angular velocity, force.

Runs are given as name → columns (a mapping with "time" and the signal names x_d, dx_d, phi, dphi, u).
Theorem 1 is blue, Theorem 2 red, the LQR baseline grey (as in the paper, plus the baseline).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from .atomic import atomic_write
from .cosim.recorder import read_csv
from .errors import InputError

__all__ = ["COLOURS", "FIGURES", "LABELS", "blank_signals", "missing_signals", "plot_runs", "read_csv_columns"]

FIGURES: tuple[tuple[str, str, str, str], ...] = (
    ("fig2_cart_position.png", "x_d", "cart position x_d (m)", "Fig. 2: cart position"),
    ("fig3_cart_velocity.png", "dx_d", "cart velocity dx_d/dt (m/s)", "Fig. 3: cart velocity"),
    ("fig4_pendulum_angle.png", "phi", "pendulum angle phi (rad)", "Fig. 4: pendulum angle"),
    ("fig5_angular_velocity.png", "dphi", "angular velocity dphi/dt (rad/s)", "Fig. 5: pendulum angular velocity"),
    ("fig6_control_signal.png", "u", "control force u (N)", "Fig. 6: control signal"),
)
COLOURS = {"theorem1": "tab:blue", "theorem2": "tab:red", "lqr": "0.55", "certified": "tab:green",
           "fuzzy": "tab:purple"}
LABELS = {"theorem1": "Theorem 1", "theorem2": "Theorem 2", "lqr": "LQR baseline",
          "certified": "certified (x0 in the certified set, max alpha)", "fuzzy": "fuzzy Lyapunov (x0 certified)"}


def read_csv_columns(path: "str | Path") -> dict[str, np.ndarray]:
    """A result file → column name → array; names also shortened to the variable part ("plant.phi" → "phi").

    Reads the CSV the master writes (FMI cross-check format) and fmpy's result CSV through
    :func:`ipoc_cosim.cosim.recorder.read_csv`, and the ``.npz`` that ``simulate --npz`` writes. Raises
    InputError (one line naming the file) for a missing, non-text, ragged, non-numeric or data-less file.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path} is a folder, expected a CSV (or .npz) file")
    if not path.is_file():
        raise InputError(f"CSV file not found: {path}")
    if path.suffix.lower() == ".npz":
        return _npz_columns(path)
    data = read_csv(path)
    names = data.dtype.names or ()
    if not names or names[0] != "time":
        raise InputError(f"{path} is not a result CSV (the first column must be 'time')")
    if data.shape[0] == 0:
        raise InputError(f"{path} has a header but no data rows")
    return _with_short_names({name: data[name] for name in names})


def _npz_columns(path: Path) -> dict[str, np.ndarray]:
    import zipfile

    from .archives import check_archive

    try:
        with zipfile.ZipFile(path) as zf:
            check_archive(zf, str(path))  # an .npz is a zip: its limits before numpy expands it
        with np.load(path, allow_pickle=False) as archive:
            if "data" not in archive.files:
                raise InputError(f"{path} is not a result .npz (no 'data' array; written by simulate --npz)")
            data = archive["data"]
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise InputError(f"{path} is not a readable .npz file: {exc}") from None
    names = data.dtype.names or ()
    if "time" not in names:
        raise InputError(f"{path} is not a result .npz (its data has no 'time' column)")
    if data.shape[0] == 0:
        raise InputError(f"{path} has no data rows")
    return _with_short_names({n: np.asarray(data[n], dtype=float) for n in names})


def _with_short_names(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = dict(cols)
    for name, col in cols.items():
        out.setdefault(name.rsplit(".", 1)[-1], col)
    return out


def missing_signals(cols: Mapping[str, np.ndarray]) -> list[str]:
    """The plotted signals (x_d, dx_d, phi, dphi, u) a run lacks."""
    return [key for _, key, _, _ in FIGURES if key not in cols]


def blank_signals(cols: Mapping[str, np.ndarray]) -> list[str]:
    """The plotted signals a run has but with no finite value (all NaN or inf: the figure would be blank)."""
    return [key for _, key, _, _ in FIGURES
            if key in cols and not np.any(np.isfinite(np.asarray(cols[key], dtype=float)))]


def plot_runs(runs: Mapping[str, Mapping[str, np.ndarray]], out_dir: "str | Path",
              title_suffix: str = "") -> list[Path]:
    """Write figures 2–6 (PNG) into out_dir; returns their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fname, key, ylabel, title in FIGURES:
        fig, ax = plt.subplots(figsize=(7.0, 3.6), dpi=110)
        for name, cols in runs.items():
            if key not in cols:
                continue
            ax.plot(cols["time"], cols[key], color=COLOURS.get(name), lw=1.3 if name != "lqr" else 1.0,
                    label=LABELS.get(name, name), zorder=3 if name != "lqr" else 2)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(title + title_suffix)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        p = out / fname
        try:  # atomically, as every output: a reader never sees half a figure, a full disk names the file
            atomic_write(p, lambda handle, fig=fig: fig.savefig(handle, format="png"))
        finally:
            plt.close(fig)
        paths.append(p)
    return paths
