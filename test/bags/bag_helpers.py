"""Helpers shared by the bag-library tests (imported by name: a unique module name, so that
it cannot be confused with another directory's conftest)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from vbi_ros.bags.types import DISPLACEMENT_BLOCK

REPO = Path(__file__).resolve().parents[2]
SCHEMA_DIR = REPO / "msg_schemas" / "msg"

# Mirrors a displacement block when msg_schemas/msg/DisplacementBlock.msg is not there (no
# n_samples field: the export then derives the sample count from channel_names).
FIXTURE_DISPLACEMENT_BLOCK = """\
std_msgs/Header header
uint64 sequence
float64 sample_period
string[] channel_names
float64[] displacement
uint8[] status
"""

T0 = 1_700_000_000_000_000_000          # a present-day epoch time, ns


def fixture_msg_dir(base: Path) -> Path:
    d = base / "msg"
    d.mkdir(parents=True, exist_ok=True)
    (d / "DisplacementBlock.msg").write_text(FIXTURE_DISPLACEMENT_BLOCK)
    return d


class Factory:
    """Builds and serializes test messages with a typestore (fields that the registered
    DisplacementBlock lacks are skipped)."""

    def __init__(self, store):
        self.store = store
        self.Time = store.types["builtin_interfaces/msg/Time"]
        self.Header = store.types["std_msgs/msg/Header"]

    def header(self, stamp_ns: int, frame_id: str = "plate"):
        return self.Header(stamp=self.Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
                           frame_id=frame_id)

    def string(self, i: int):
        return self.store.types["std_msgs/msg/String"](data=f"message {i}")

    def diagnostics(self, i: int, stamp_ns: int):
        s = self.store.types
        kv = s["diagnostic_msgs/msg/KeyValue"]
        st = s["diagnostic_msgs/msg/DiagnosticStatus"](
            level=i % 3, name=f"laser_{i % 4}",
            message="ok" if i % 3 == 0 else "warn", hardware_id="ild1402",
            values=[kv(key="seq", value=str(i)), kv(key="rate", value="1500")])
        return s["diagnostic_msgs/msg/DiagnosticArray"](header=self.header(stamp_ns),
                                                       status=[st])

    def block(self, seq: int, stamp_ns: int, dt: float, names, values, status=None,
              first_index: int = 0, positions=None):
        fields = {n for n, _ in self.store.fielddefs[DISPLACEMENT_BLOCK][1]}
        values = np.asarray(values, dtype=float)
        n = values.shape[0]
        status = np.zeros(values.shape, np.uint8) if status is None else status
        kw = dict(header=self.header(stamp_ns), sequence=seq, sample_period=dt,
                  channel_names=list(names), displacement=values.ravel().copy(),
                  status=np.asarray(status, np.uint8).ravel().copy(),
                  first_sample_index=first_index, n_samples=n,
                  positions=np.asarray(positions if positions is not None else
                                       np.arange(len(names), dtype=float)))
        cls = self.store.types[DISPLACEMENT_BLOCK]
        return cls(**{k: v for k, v in kw.items() if k in fields})

    def cdr(self, msg) -> bytes:
        return bytes(self.store.serialize_cdr(msg, msg.__msgtype__))


def messages_equal(a, b) -> bool:
    """Field-by-field equality of a rosbags-decoded message ``a`` and a message ``b`` decoded
    by any library (rosbags dataclass or mcap_ros2 object): recursion over a's fields."""
    if hasattr(a, "__dataclass_fields__"):
        return all(messages_equal(getattr(a, f.name), getattr(b, f.name))
                   for f in dataclasses.fields(a)
                   if f.name != "__msgtype__" and not f.name.isupper())  # constants
    if isinstance(a, (list, tuple, np.ndarray)):
        b = list(b) if not isinstance(b, (bytes, bytearray)) else list(b)
        if len(a) != len(b):
            return False
        if len(a) and hasattr(a[0], "__dataclass_fields__"):
            return all(messages_equal(x, y) for x, y in zip(a, b))
        x, y = np.asarray(a), np.asarray(b)
        floats = x.dtype.kind == "f" or y.dtype.kind == "f"
        return bool(np.array_equal(x, y, equal_nan=floats))
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return a == b
