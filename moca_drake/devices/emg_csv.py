"""Reading raw EMG recorded as CSV.

Format: a header line ``time_s,biceps,triceps`` (more columns are allowed and ignored; these three
are required, in any order), then one row per sample: time in seconds (strictly increasing, uniform
within 5%) and the raw EMG of the right arm's biceps and triceps brachii in any consistent unit (V
or mV; MVC normalization removes it). Lines starting with ``#`` are comments.
"""

from dataclasses import dataclass
import csv
import io
from pathlib import Path

import numpy as np

from moca_drake.errors import InputError
from moca_drake.human.human_signal import EMG_CHANNELS

REQUIRED = ("time_s",) + EMG_CHANNELS


class EmgCsvError(InputError):
    """A malformed EMG file; the message names the file and the line."""


@dataclass
class EmgRecording:
    path: str
    sample_rate: float
    times_s: np.ndarray  # (n,)
    samples: np.ndarray  # (n, 2): biceps, triceps


def read_emg_csv(path: str | Path) -> EmgRecording:
    path = Path(path)
    if not path.is_file():
        raise EmgCsvError(f"{path}: no such EMG file.")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        raise EmgCsvError(f"{path}: line {line}: not text (byte {raw[e.start]:#04x} is not UTF-8): a CSV file expected.") from None
    if "\0" in text:
        raise EmgCsvError(f"{path}: line {text[:text.index(chr(0))].count(chr(10)) + 1}: a NUL byte: a CSV file expected.")
    try:
        rows = [(i + 1, r) for i, r in enumerate(csv.reader(io.StringIO(text, newline="")))
                if r and not r[0].lstrip().startswith("#")]
    except csv.Error as e:
        raise EmgCsvError(f"{path}: not a readable CSV file ({e}).") from None
    if not rows:
        raise EmgCsvError(f"{path}: empty (a header {','.join(REQUIRED)} and samples expected).")
    header_line, header = rows[0]
    header = [h.strip() for h in header]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise EmgCsvError(f"{path}: line {header_line}: header lacks {', '.join(missing)} (found {', '.join(header)}).")
    cols = [header.index(c) for c in REQUIRED]
    data = np.empty((len(rows) - 1, 3))
    for k, (line, row) in enumerate(rows[1:]):
        try:
            data[k] = [float(row[c]) for c in cols]
        except (ValueError, IndexError):
            raise EmgCsvError(f"{path}: line {line}: expected numbers in {', '.join(REQUIRED)}, got {row}.") from None
        if not np.all(np.isfinite(data[k])):
            raise EmgCsvError(f"{path}: line {line}: NaN or Inf.")
    if len(data) < 2:
        raise EmgCsvError(f"{path}: fewer than two samples.")
    dt = np.diff(data[:, 0])
    if np.any(dt <= 0):
        bad = int(np.argmax(dt <= 0)) + 1
        raise EmgCsvError(f"{path}: line {rows[bad + 1][0]}: time does not increase.")
    mean = float(dt.mean())
    if np.any(np.abs(dt - mean) > 0.05 * mean):
        bad = int(np.argmax(np.abs(dt - mean) > 0.05 * mean)) + 1
        raise EmgCsvError(f"{path}: line {rows[bad + 1][0]}: the sampling is not uniform ({dt[bad - 1]} s step).")
    return EmgRecording(path=str(path), sample_rate=1.0 / mean, times_s=data[:, 0], samples=data[:, 1:])
