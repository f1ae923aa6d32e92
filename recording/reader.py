"""Read a run's ``.rrd`` recording back, check it, and print its summary table.

:func:`read_recording` rebuilds ``(t, signals, static)`` in the data contract's
shapes (see :mod:`posforce.report.summary`) from the entities of :mod:`posforce.recording.writer`;
:func:`check_recording` lists what is wrong with it; :func:`inspect_main` is
``posforce inspect``.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..report.summary import format_summary
from ..simulation.metrics import summarize
from .schema import (
    OPTIONAL_VECTOR_ENTITIES,
    SCALAR_ENTITIES,
    TIMELINE,
    VECTOR_ENTITIES,
    WORLD_ENTITIES,
    adaptation_entities,
    optional_entities,
)

#: signals rebuilt from the scalar entities: name -> number of columns
_SCALAR_SIGNALS = {
    "e": 3,
    "lambda_h": 1,
    "lambda_d": 1,
    "e_lambda": 1,
    "phi": 1,
    "u": 4,
    "u_f": 1,
    "V": 1,
}


def _sort_key(rb) -> np.ndarray:
    """Row ids (TUIDs, big-endian time + counter) as a sortable (n, 2) uint64 array."""
    raw = rb.column("rerun.controls.RowId").to_numpy(zero_copy_only=False)
    buf = np.frombuffer(b"".join(raw), dtype=">u8").reshape(-1, 2)
    return buf.astype(np.uint64)


def _read_chunks(path: Path):
    from rerun.chunk import RrdReader

    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a file")
    try:
        with warnings.catch_warnings():
            # a file cut short (interrupted or killed run) has no footer: the reader warns
            # that it scans the whole file, which is what stream() does anyway
            warnings.simplefilter("ignore")
            reader = RrdReader(path)
            if not reader.recordings():
                raise RecordingError(f"{path}: holds no recording")
            chunks = list(reader.stream())
    except RecordingError:
        raise
    except Exception as exc:  # the reader raises various errors on a damaged file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordingError(f"{path}: not a readable Rerun recording ({first})") from exc
    return chunks


def read_raw(path: str | Path) -> tuple[dict[str, tuple[np.ndarray, list]], dict[str, dict]]:
    """Temporal data per entity ``{path: (times_ns, values)}`` sorted by time then row, and
    static data ``{path: {component: value}}`` (latest row wins)."""
    path = Path(path)
    temporal: dict[str, list] = {}
    static: dict[str, dict] = {}
    for chunk in _read_chunks(path):
        rb = chunk.to_record_batch()
        entity = chunk.entity_path
        names = rb.schema.names
        data_cols = [c for c in names if c != "rerun.controls.RowId" and ":" in c]
        if chunk.is_static:
            for c in data_cols:
                vals = rb.column(c).to_pylist()
                if vals and vals[-1] is not None:
                    static.setdefault(entity, {})[c] = vals[-1]
            continue
        if TIMELINE not in names:
            continue
        times = rb.column(TIMELINE).cast("int64").to_numpy()
        keys = _sort_key(rb)
        for c in data_cols:
            temporal.setdefault(f"{entity}#{c}", []).append((times, keys, rb.column(c).to_pylist()))
    out: dict[str, tuple[np.ndarray, list]] = {}
    for key, parts in temporal.items():
        times = np.concatenate([p[0] for p in parts])
        keys = np.concatenate([p[1] for p in parts])
        vals = [v for p in parts for v in p[2]]
        order = np.lexsort((keys[:, 1], keys[:, 0], times))
        out[key] = (times[order], [vals[i] for i in order])
    return out, static


def time_span(path: str | Path) -> tuple[float, float] | None:
    """The first and last ``sim_time`` of a recording [s], or None when it has no samples.

    Raises :class:`RecordingError` for a missing or unreadable file.
    """
    lo, hi = None, None
    for chunk in _read_chunks(Path(path)):
        if chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        if TIMELINE not in rb.schema.names or rb.num_rows == 0:
            continue
        times = rb.column(TIMELINE).cast("int64").to_numpy()
        lo = int(times.min()) if lo is None else min(lo, int(times.min()))
        hi = int(times.max()) if hi is None else max(hi, int(times.max()))
    if lo is None:
        return None
    return lo * 1e-9, hi * 1e-9


def _text(static: dict[str, dict], entity: str) -> str | None:
    comp = static.get(entity, {}).get("TextDocument:text")
    if comp is None:
        return None
    return comp[0] if isinstance(comp, list) else comp


def _json_doc(static: dict[str, dict], entity: str) -> dict | None:
    text = _text(static, entity)
    if text is None:
        return None
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return None


def read_recording(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray], dict]:
    """``(t, signals, static)`` of a recording made by :class:`posforce.recording.writer.Recorder`.

    ``t`` is in seconds (rounded to the nanoseconds Rerun stores); ``signals`` holds
    every signal of the data contract that was recorded (not the drawing points);
    ``static`` is the logged metadata with ``desired_path`` ((M, 2) array), ``extra``
    (``None`` when the run did not finish) and ``entities`` (the entity paths found).
    Raises :class:`RecordingError` for a missing or unreadable file.
    """
    raw, stat = read_raw(path)
    meta = _json_doc(stat, "/meta/static")
    if meta is None:
        raise RecordingError(
            f"{path}: no posforce metadata (/meta/static): not a posforce recording?"
        )
    meta["extra"] = _json_doc(stat, "/meta/extra")
    meta["scenario_text"] = _text(stat, "/meta/scenario") or meta.get("scenario_text", "")
    strips = stat.get("/world/desired_path", {}).get("LineStrips3D:strips")
    meta["desired_path"] = np.asarray(strips[0], dtype=float)[:, :2] if strips else np.zeros((0, 2))
    entities = {k.split("#", 1)[0] for k in raw} | set(stat)
    meta["entities"] = sorted(e for e in entities if not e.startswith("/__"))

    ref = raw.get("/errors/e1#Scalars:scalars")
    if ref is None:
        return np.zeros(0), {}, meta
    meta["time_mismatch"] = []
    meta["notes"] = []
    # a run killed while a segment was being written can leave some entities with
    # part of that segment: keep the samples every scalar entity has (a common prefix)
    series = [
        raw[f"{e}#Scalars:scalars"][0] for e in SCALAR_ENTITIES if f"{e}#Scalars:scalars" in raw
    ]
    series += [
        raw[k][0]
        for k in raw
        if k.startswith(("/signals/", "/adaptation/")) and k.endswith("#Scalars:scalars")
    ]
    longest = max(series, key=len)
    n = min(len(x) for x in series)
    if all(np.array_equal(x[:n], longest[:n]) for x in series):
        if any(len(x) != n for x in series):
            meta["notes"].append(f"last segment incomplete: kept {n} of {len(longest)} samples")
        t_ns = longest[:n]
    else:
        t_ns = ref[0]
        n = t_ns.size
    t = t_ns.astype(float) * 1e-9

    def column(entity: str) -> np.ndarray | None:
        got = raw.get(f"{entity}#Scalars:scalars")
        if got is None:
            return None
        times, vals = got
        if times.size < n or not np.array_equal(times[:n], t_ns):
            meta["time_mismatch"].append(entity)
            return None
        return np.asarray(vals[:n], dtype=float).reshape(n, -1)

    signals: dict[str, np.ndarray] = {}
    for name, dim in _SCALAR_SIGNALS.items():
        cols = [None] * dim
        for entity, (sig, col) in SCALAR_ENTITIES.items():
            if sig == name:
                cols[col] = column(entity)
        if all(c is not None for c in cols):
            signals[name] = np.hstack(cols)
    for entity, name in {**VECTOR_ENTITIES, **OPTIONAL_VECTOR_ENTITIES}.items():
        arr = column(entity)
        if arr is not None:
            signals[name] = arr
    names = list(meta.get("unknowns") or [])
    ahat_entities = sorted(e for e in meta["entities"] if e.startswith("/adaptation/"))
    wanted = adaptation_entities(names)
    if not all(e in ahat_entities for e in wanted):  # recorded under fallback names a0_hat, ...
        wanted = ahat_entities
    cols = [column(e) for e in wanted]
    if cols and all(c is not None for c in cols):
        signals["a_hat"] = np.hstack(cols)
    else:
        signals["a_hat"] = np.zeros((n, 0))
    return t, signals, meta


def expected_entities(static: dict) -> list[str]:
    """The entities a complete recording of this case must hold."""
    return sorted(
        [*SCALAR_ENTITIES, *VECTOR_ENTITIES, *WORLD_ENTITIES]
        + ["/meta/parameters", "/meta/scenario", "/meta/static", "/meta/extra"]
        + adaptation_entities(static.get("unknowns") or [])
        + optional_entities(static)
    )


def check_recording(t: np.ndarray, signals: dict[str, np.ndarray], static: dict) -> list[str]:
    """What is wrong with a recording read by :func:`read_recording`; empty when it is fine.

    Checks: every documented entity present (``/meta/extra`` included, i.e. the run
    reached ``finish``), the recorded status (if any) is "completed", one common time
    base, times non-decreasing from 0 up to the horizon (``static['horizon']``,
    ``static['scenario']['simulation']['horizon']`` or ``params['T']``, when given),
    all values finite.
    """
    problems: list[str] = []
    found = set(static.get("entities") or [])
    missing = [e for e in expected_entities(static) if e not in found]
    if "/meta/extra" in missing:
        problems.append("no end-of-run data (/meta/extra): the run did not finish")
        missing.remove("/meta/extra")
    if missing:
        problems.append("missing entities: " + ", ".join(missing))
    extra = static.get("extra")
    status = extra.get("status") if isinstance(extra, dict) else None
    if status not in (None, "completed"):
        problems.append(f"run status: {status}")
    for entity in static.get("time_mismatch") or []:
        problems.append(f"{entity}: times differ from /errors/e1")
    if t.size == 0:
        problems.append("no samples")
        return problems
    if np.any(np.diff(t) < 0):
        problems.append("times go backwards")
    if abs(t[0]) > 1e-6:
        problems.append(f"time starts at {t[0]:.6g} s, not 0")
    scenario = static.get("scenario") if isinstance(static.get("scenario"), dict) else {}
    horizon = static.get("horizon", (scenario.get("simulation") or {}).get("horizon"))
    if horizon is None:
        horizon = (static.get("params") or {}).get("T")
    if horizon is not None:
        try:
            horizon = float(horizon)
        except (TypeError, ValueError):
            horizon = None
    if (
        horizon is not None
        and math.isfinite(horizon)
        and abs(t[-1] - horizon) > 1e-6 * max(1, horizon)
    ):
        problems.append(f"time ends at {t[-1]:.6g} s, not at the horizon {horizon:.6g} s")
    for name in ("e", "lambda_h", "e_lambda", "phi", "u", "V"):
        if name not in signals:
            problems.append(f"signal {name} not recorded")
    for name, arr in signals.items():
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.argwhere(bad)[0][0])
            problems.append(
                f"{name}: {int(bad.sum())} non-finite values (first at t = {t[i]:.6g} s)"
            )
    dp = static.get("desired_path")
    if dp is not None and np.size(dp) and not np.all(np.isfinite(dp)):
        problems.append("desired_path: non-finite values")
    return problems


def inspect_main(path: str | Path, as_json: bool = False) -> int:
    """Print a recording's summary table (or JSON).

    Returns the exit code: 0 when the checks pass, 1 when they fail, 2 when the file
    is missing or unreadable (one line on stderr, no traceback).
    """
    try:
        t, signals, static = read_recording(path)
    except RecordingError as exc:
        print(f"posforce inspect: {exc}", file=sys.stderr)
        return 2
    problems = check_recording(t, signals, static)
    case = str(static.get("case", "run"))
    summary = None
    if t.size and all(k in signals for k in ("e", "e_lambda", "phi")):
        computed = summarize(t, signals)
        # the recorded end-of-run data may repeat the summary: recompute those rows
        # from the recorded signals, append the rest as recorded
        recorded = static.get("extra") or {}
        extra = {k: v for k, v in recorded.items() if k not in computed}
        summary = summarize(t, signals, extra)
        # the run took its peaks and its negative-contact intervals over every solver
        # step (its dense output), which the recorded grid does not hold: the recorded
        # ones are kept
        summary.update({k: v for k, v in recorded.items()
                        if k.startswith(("peak_", "min_", "max_", "negative_"))})
    if as_json:
        doc = {
            "path": str(path),
            "case": case,
            "ok": not problems,
            "problems": problems,
            "summary": summary,
            "t_span": [float(t[0]), float(t[-1])] if t.size else None,
            "notes": static.get("notes") or [],
            "entities": static.get("entities"),
            "unknowns": static.get("unknowns"),
            "extra": static.get("extra"),
        }
        print(json.dumps(doc, indent=2, default=str))
    else:
        print(
            f"{path}: {case}, {t.size} samples"
            + (f", t = {t[0]:.6g} .. {t[-1]:.6g} s" if t.size else "")
        )
        if summary is not None:
            print(format_summary({case: summary}))
        for note in static.get("notes") or []:
            print(f"note: {note}")
        for p in problems:
            print(f"problem: {p}")
        print("checks: " + ("passed" if not problems else f"{len(problems)} failed"))
    return 0 if not problems else 1
