"""Bulk insert of certificate rows for fleet certification.

PostgreSQL gets ``COPY ... FROM STDIN`` (psycopg's copy protocol); SQLite one
prepared ``executemany``.  Both bypass SQLAlchemy's per-row parameter
processing, which dominates at a million rows, but keep its encodings: the
time columns go through the column type's own bind processor (computed once,
they are the same for every row), and ``inputs`` is stored as the canonical
JSON text whose SHA-256 is ``inputs_hash``.  Other back ends fall back to a
Core ``executemany``.  Everything runs on the caller's connection, inside its
transaction.
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from itertools import repeat
from typing import TYPE_CHECKING, Any, cast

from sqlalchemy import Connection, Table, insert

from utm.registry.models import Certificate

if TYPE_CHECKING:
    from utm.registry.pair_records import PairRadius

__all__ = ["COLUMNS", "Same", "insert_certificates", "insert_columns"]

COLUMNS = (
    "id",
    "ownship_id",
    "obstacle_id",
    "phase",
    "inputs",
    "inputs_hash",
    "r_v",
    "r_e",
    "r_s",
    "r_s_plus_r_o",
    "v_o",
    "condition_iii",
    "speed_margin",
    "cooperative",
    "formula_name",
    "formula_version",
    "tau_dm_meaning",
    "n_max",
    "age_bound",
    "risk_per_hour",
    "run_probability",
    "issued_at",
    "expires_at",
    "issued_by",
    "status",
    "jws",
    "signing_kid",
)
"""Columns written for a new certificate, in the order of the tuples below."""


def _table() -> Table:
    return cast(Table, Certificate.__table__)


def _chunks(rows: Iterable[tuple[Any, ...]], size: int) -> Iterator[list[tuple[Any, ...]]]:
    chunk: list[tuple[Any, ...]] = []
    for row in rows:
        chunk.append(row)
        if len(chunk) >= size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


Progress = Callable[[int], None]
"""Called with the number of rows written so far, after every chunk; raising stops the insert."""


def insert_certificates(
    conn: Connection,
    rows: Iterable[tuple[Any, ...]],
    *,
    columns: tuple[str, ...] = COLUMNS,
    chunk_size: int = 20_000,
    progress: Progress | None = None,
) -> None:
    """Insert new certificate rows: tuples in ``columns`` order, ``inputs`` (if written) as canonical JSON text.

    Times are aware UTC datetimes, booleans Python bools, as the ORM takes them.
    ``progress`` (if given) is called after every ``chunk_size`` rows; an
    exception it raises (a cancelled job) propagates and the caller's
    transaction rolls the rows back.
    """
    dialect = conn.dialect
    cols = ", ".join(columns)
    if dialect.name == "postgresql":
        raw: Any = conn.connection.driver_connection
        with raw.cursor() as cur, cur.copy(f"COPY {_table().name} ({cols}) FROM STDIN") as copy:
            done = 0
            for chunk in _chunks(rows, chunk_size):
                for row in chunk:
                    copy.write_row(row)
                done += len(chunk)
                if progress is not None:
                    progress(done)
        return
    done = 0
    if dialect.name == "sqlite":
        table = _table()
        procs = [None if name == "inputs" else table.c[name].type.bind_processor(dialect) for name in columns]
        active = [(k, p) for k, p in enumerate(procs) if p is not None]  # inputs: already JSON text
        sql = f"INSERT INTO {table.name} ({cols}) VALUES ({', '.join('?' * len(columns))})"
        for chunk in _chunks(rows, chunk_size):
            if active:
                converted = []
                for row in chunk:
                    values = list(row)
                    for k, proc in active:
                        values[k] = proc(values[k])
                    converted.append(tuple(values))
                chunk = converted
            conn.exec_driver_sql(sql, chunk)
            done += len(chunk)
            if progress is not None:
                progress(done)
        return
    stmt = insert(_table())
    for chunk in _chunks(rows, chunk_size):
        dicts = [dict(zip(columns, row, strict=True)) for row in chunk]
        for d in dicts:
            if "inputs" in d:
                d["inputs"] = json.loads(d["inputs"])
        conn.execute(stmt, dicts)
        done += len(chunk)
        if progress is not None:
            progress(done)


def certificate_row(
    rec: PairRadius,
    *,
    cert_id: str,
    phase: str,
    issued_by: str,
    issued_at: Any,
    expires_at: Any,
    signed: tuple[str, str] | None = None,
) -> tuple[Any, ...]:
    """One tuple in :data:`COLUMNS` order for :func:`insert_certificates`; ``signed`` is ``(jws, kid)``."""
    jws, kid = signed if signed is not None else (None, None)
    return (
        cert_id,
        rec.ownship_id,
        rec.obstacle_id,
        phase,
        rec.inputs_json,
        rec.inputs_hash,
        rec.r_v,
        rec.r_e,
        rec.r_s,
        rec.r_s_plus_r_o,
        rec.v_o,
        rec.condition_iii,
        rec.speed_margin,
        rec.cooperative,
        rec.formula_name,
        rec.formula_version,
        rec.tau_dm_meaning,
        rec.n_max,
        rec.age_bound,
        rec.risk_per_hour,
        rec.run_probability,
        issued_at,
        expires_at,
        issued_by,
        "valid",
        jws,
        kid,
    )


@dataclass(frozen=True)
class Same:
    """A column with the same value in every row."""

    value: Any


_COPY_ESCAPES = str.maketrans({"\\": "\\\\", "\t": "\\t", "\n": "\\n", "\r": "\\r"})


def _copy_text(value: Any) -> str:
    """One value in PostgreSQL's COPY text format (floats as their shortest round-trip repr: exact)."""
    if value is None:
        return "\\N"
    if isinstance(value, bool):
        return "t" if value else "f"
    if isinstance(value, dt.datetime):
        return value.isoformat()
    if isinstance(value, float):
        return repr(value)
    return str(value).translate(_COPY_ESCAPES)


def _copy_column(values: Sequence[Any]) -> Iterable[str]:
    first = values[0]
    if isinstance(first, bool):
        return map({True: "t", False: "f"}.__getitem__, values)
    if isinstance(first, float):
        return map(float.__repr__, values)
    if isinstance(first, int):
        return map(int.__repr__, values)
    if isinstance(first, str):
        return map(str.translate, values, repeat(_COPY_ESCAPES))
    return map(_copy_text, values)


def insert_columns(
    conn: Connection,
    columns: tuple[str, ...],
    chunks: Iterable[Sequence[Sequence[Any] | Same]],
    *,
    progress: Progress | None = None,
) -> None:
    """Insert certificate rows given a chunk at a time, each chunk by column: values, or :class:`Same`.

    On PostgreSQL each chunk's COPY text is built a column at a time (``map`` and ``str.join``, no
    Python code per row), several times faster than :func:`insert_certificates`' rows, and a writer thread
    sends it while the next chunk is built; a column's values share one Python type.  Elsewhere the rows
    go to :func:`insert_certificates`.  ``progress`` is told the rows written after every chunk.
    """
    done = 0
    if conn.dialect.name != "postgresql":
        for chunk in chunks:
            m = next(len(v) for v in chunk if not isinstance(v, Same))
            cols = [repeat(v.value, m) if isinstance(v, Same) else v for v in chunk]
            insert_certificates(conn, zip(*cols, strict=False), columns=columns, chunk_size=max(m, 1))
            done += m
            if progress is not None:
                progress(done)
        return
    from psycopg.copy import QueuedLibpqWriter  # the PostgreSQL driver, only needed here

    raw: Any = conn.connection.driver_connection
    sql = f"COPY {_table().name} ({', '.join(columns)}) FROM STDIN"
    with raw.cursor() as cur, cur.copy(sql, writer=QueuedLibpqWriter(cur)) as copy:
        for chunk in chunks:
            m = next(len(v) for v in chunk if not isinstance(v, Same))
            parts = [repeat(_copy_text(v.value), m) if isinstance(v, Same) else _copy_column(v) for v in chunk]
            copy.write("\n".join(map("\t".join, zip(*parts, strict=False))) + "\n")
            done += m
            if progress is not None:
                progress(done)
