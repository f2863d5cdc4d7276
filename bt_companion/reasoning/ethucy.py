"""Reader of the ETH/UCY annotation format: ``obsmat.txt`` trajectories and ``groups.txt`` labels.

Why a reader of our own: the files are tiny whitespace tables, but they have quirks that
matter for scoring (seq_eth lists some people on two lines, a line can repeat an ID, blank
lines occur), and a bad file must be reported with its name and line, never as a numpy
traceback from the CLI.

``obsmat.txt`` rows are ``frame id x z y vx vz vy`` (metres, m/s; the z columns are unused).
Frames are annotated at 2.5 Hz; the frame number steps by a sequence-specific constant
(6 in seq_eth, 10 in seq_hotel), which :func:`read_obsmat` infers from the data.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bt_companion.errors import UserError

#: Annotation period of ETH/UCY (2.5 Hz); the frame step is inferred, the period is not.
ANNOTATION_PERIOD_S = 0.4


@dataclass(frozen=True)
class Obsmat:
    """All observations of one sequence, sorted by (frame, id).

    ``frames``/``ids`` are int arrays, ``xy`` and ``vxy`` are (K, 2) float arrays in metres and
    m/s. ``frame_step`` is the frame-number increment between consecutive annotations and
    ``seconds_per_frame`` converts a frame difference to seconds.
    """

    frames: np.ndarray
    ids: np.ndarray
    xy: np.ndarray
    vxy: np.ndarray
    frame_step: int
    path: str

    @property
    def seconds_per_frame(self) -> float:
        return ANNOTATION_PERIOD_S / self.frame_step

    def person_ids(self) -> list[int]:
        return sorted({int(i) for i in self.ids})


_MAX_INDEX = 2**31  # frames and person IDs are integers; beyond this a file is corrupt, not big
#: The largest annotation file read (bytes); seq_eth's obsmat.txt, the largest of ETH/UCY, is 1.2 MB.
MAX_FILE_BYTES = 64_000_000


def _read_text(p: Path, what: str) -> str:
    """The file as UTF-8 text (ASCII in practice); a read or decoding error names the file and line."""
    try:
        with p.open("rb") as fh:  # bounded: a device or a huge file is not read whole
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise UserError(f"{p}: cannot read {what} file ({exc.strerror or exc})") from None
    if len(data) > MAX_FILE_BYTES:
        raise UserError(f"{p}: over the {MAX_FILE_BYTES} byte limit of a {what} file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise UserError(f"{p}:{line}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def read_obsmat(path: str | Path) -> Obsmat:
    """Parse ``obsmat.txt``; raise :class:`UserError` naming the file and line of any bad row."""
    p = Path(path)
    text = _read_text(p, "obsmat")
    rows: list[tuple[int, int, float, float, float, float]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 8:
            raise UserError(
                f"{p}:{lineno}: expected 8 columns 'frame id x z y vx vz vy', found {len(fields)}"
            )
        try:
            vals = [float(f) for f in fields]
        except ValueError as exc:
            raise UserError(f"{p}:{lineno}: not a number ({exc})") from exc
        if not all(np.isfinite(vals)):
            raise UserError(f"{p}:{lineno}: non-finite value")
        frame, pid = vals[0], vals[1]
        if not (0 <= frame < _MAX_INDEX and 0 <= pid < _MAX_INDEX):
            raise UserError(f"{p}:{lineno}: frame and id must be integers in 0..{_MAX_INDEX - 1}, "
                            f"got {fields[0]} {fields[1]}")
        if frame != int(frame) or pid != int(pid):
            raise UserError(f"{p}:{lineno}: frame and id must be integers, got {fields[0]} {fields[1]}")
        rows.append((int(frame), int(pid), vals[2], vals[4], vals[5], vals[7]))
    if not rows:
        raise UserError(f"{p}: no observations")
    arr = np.array(rows, dtype=float)
    order = np.lexsort((arr[:, 1], arr[:, 0]))
    arr = arr[order]
    frames = arr[:, 0].astype(int)
    ids = arr[:, 1].astype(int)
    seen: set[tuple[int, int]] = set()
    for f, i in zip(frames.tolist(), ids.tolist(), strict=True):
        if (f, i) in seen:
            raise UserError(f"{p}: person {i} appears twice in frame {f}")
        seen.add((f, i))
    return Obsmat(
        frames=frames,
        ids=ids,
        xy=arr[:, 2:4].copy(),
        vxy=arr[:, 4:6].copy(),
        frame_step=_infer_frame_step(frames, ids, p),
        path=str(p),
    )


def _infer_frame_step(frames: np.ndarray, ids: np.ndarray, path: Path) -> int:
    """The most common frame difference between a person's consecutive observations."""
    diffs: Counter[int] = Counter()
    order = np.lexsort((frames, ids))
    f, i = frames[order], ids[order]
    same = i[1:] == i[:-1]
    for d in (f[1:] - f[:-1])[same].tolist():
        if d > 0:
            diffs[int(d)] += 1
    if not diffs:
        # Every person seen once: fall back to the spacing of distinct frames.
        uniq = np.unique(frames)
        if len(uniq) < 2:
            raise UserError(f"{path}: cannot infer the frame step from a single frame")
        return int(np.min(np.diff(uniq)))
    return diffs.most_common(1)[0][0]


def read_groups(path: str | Path, known_ids: set[int] | None = None) -> list[frozenset[int]]:
    """Parse ``groups.txt`` into disjoint groups of two or more IDs.

    Lines that share an ID are merged (union-find), since seq_eth lists some people on two
    lines; lines with fewer than two distinct IDs are not groups. With ``known_ids``, an ID
    absent from obsmat is an error naming the line, because it means the two files do not
    belong together.
    """
    p = Path(path)
    text = _read_text(p, "groups")
    parent: dict[int, int] = {}

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        try:
            vals = [float(f) for f in fields]
        except ValueError as exc:
            raise UserError(f"{p}:{lineno}: IDs must be integers ({exc})") from exc
        if not all(math.isfinite(v) and 0 <= v < _MAX_INDEX for v in vals) or any(v != int(v) for v in vals):
            raise UserError(f"{p}:{lineno}: IDs must be integers in 0..{_MAX_INDEX - 1}, got {line.strip()!r}")
        line_ids = sorted({int(v) for v in vals})
        if known_ids is not None:
            unknown = [i for i in line_ids if i not in known_ids]
            if unknown:
                raise UserError(f"{p}:{lineno}: ID(s) {unknown} do not occur in the obsmat file")
        if len(line_ids) < 2:
            continue
        for i in line_ids:
            parent.setdefault(i, i)
        root = find(line_ids[0])
        for i in line_ids[1:]:
            parent[find(i)] = root
    comps: dict[int, set[int]] = {}
    for i in parent:
        comps.setdefault(find(i), set()).add(i)
    return sorted((frozenset(c) for c in comps.values()), key=min)
