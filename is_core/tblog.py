"""Optional TensorBoard logging of a run: every ``metrics.csv`` column as a scalar per seed.

``metrics.csv`` stays the source of truth (figures, the sweep and resume read it); the event files
are a view of it for those who watch runs in TensorBoard. They go to ``<run folder>/tensorboard``,
one tag per column and seed, ``<column>/seed<k>``, at the row's environment step. The package is
an optional extra (``pip install tensorboard``, or ``pip install is_core[tensorboard]``); asking
for the log without it is refused up front with that command.

    python -m is_core train --out runs/x --log tensorboard ...
    tensorboard --logdir runs/x/tensorboard
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Sequence

#: the loggers ``--log`` accepts
LOGGERS = ("tensorboard",)
#: metrics columns that are no scalars of their own (the row's coordinates and labels)
KEYS = ("step", "seed", "scheme", "env")
SUBDIR = "tensorboard"


def check_loggers(names: Iterable[str]) -> tuple[str, ...]:
    """The requested loggers, validated (unknown names and a missing package are errors)."""
    names = tuple(dict.fromkeys(names))
    unknown = [n for n in names if n not in LOGGERS]
    if unknown:
        raise ValueError(f"unknown logger(s) {unknown}; allowed: {', '.join(LOGGERS)}")
    if "tensorboard" in names:
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise ValueError("--log tensorboard needs the tensorboard package: pip install tensorboard "
                             "(an optional extra of is_core: pip install 'is_core[tensorboard]')") from None
    return names


def scalars(row: dict[str, Any]) -> dict[str, float]:
    """The numeric, finite columns of one metrics row, tagged ``<column>/seed<k>``."""
    out = {}
    for k, v in row.items():
        if k in KEYS or isinstance(v, (str, bool)) or v is None:
            continue
        v = float(v)
        if math.isfinite(v):
            out[f"{k}/seed{row['seed']}"] = v
    return out


class TensorBoardLog:
    """Writes the metrics rows it has not written yet (``start``: rows already logged, e.g. the
    ones restored from a checkpoint on resume) as scalars under ``run_dir/tensorboard``."""

    def __init__(self, run_dir: str | Path, start: int = 0):
        from torch.utils.tensorboard import SummaryWriter

        self.dir = Path(run_dir) / SUBDIR
        self.writer = SummaryWriter(log_dir=str(self.dir))
        self.written = start

    def write(self, rows: Sequence[dict[str, Any]]) -> None:
        for row in rows[self.written:]:
            for tag, value in scalars(row).items():
                self.writer.add_scalar(tag, value, global_step=int(row["step"]))
        self.written = len(rows)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def make_loggers(names: Iterable[str], run_dir: str | Path | None, start: int = 0) -> list[TensorBoardLog]:
    names = check_loggers(names)
    if names and run_dir is None:
        raise ValueError("--log needs a run folder to write to")
    return [TensorBoardLog(run_dir, start) for n in names if n == "tensorboard"]


def read_scalars(run_dir: str | Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of a run's event files: tag -> [(step, value), ...] in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(Path(run_dir) / SUBDIR), size_guidance={"scalars": 0})
    acc.Reload()
    return {t: sorted((e.step, e.value) for e in acc.Scalars(t)) for t in acc.Tags()["scalars"]}
