"""Importers: ControlDesk .mat (X/Y struct, written with scipy.io.savemat), MDF4 (written with
asammdf) and CSV recordings become DisplacementBlock bags whose values and times equal the
source. Tolerances: values rtol 1e-12 (one multiply-add and a unit factor in float64); times
|t_bag - t_source| <= 2e-9 s (stamps are rounded to 1 ns and sample k of a block is at
stamp + k * sample_period)."""
from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
import scipy.io

from vbi_ros.bags import (ImportFormatError, MissingMessageTypeError, export_bag,
                          import_recording, load_channel_map)
from vbi_ros.bags.importers import format_import, read_controldesk_mat
from vbi_ros.bags.types import load_typestore

FS = 1500.0
TIME_TOL = 2e-9
RTOL = 1e-12


def source_signals(n=1200, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    a = 5.0 * np.sin(2 * np.pi * 3 * t) + rng.normal(size=n) * 0.01       # mm
    b = 2.0 + 0.5 * np.cos(2 * np.pi * 7 * t)                               # volts
    return t, a, b


def write_controldesk_mat(path, t, signals, units):
    """The ControlDesk export layout: <name>.X(1).Data is time, <name>.Y(k).Name/.Data."""
    xdt = [("Name", "O"), ("Type", "O"), ("Data", "O"), ("Unit", "O")]
    X = np.zeros((1, 1), dtype=xdt)
    X[0, 0] = ("Time", "Time", t.reshape(1, -1), "s")
    ydt = [("Name", "O"), ("Type", "O"), ("Raster", "O"), ("Data", "O"), ("Unit", "O"),
           ("XIndex", "O")]
    Y = np.zeros((1, len(signals)), dtype=ydt)
    for k, (name, data) in enumerate(signals.items()):
        Y[0, k] = (name, "Value", "Sampling 1.5 kHz", data.reshape(1, -1), units[name], 1.0)
    scipy.io.savemat(str(path), {"Measurement1": {
        "X": X, "Y": Y, "Description": "vbi rig run 7", "RTProgram": "vbi_rig.sdf"}})


def read_bag_samples(bag, tmp_path):
    res = export_bag(bag, tmp_path / "export", fmt="npz")
    (topic,) = res.topics
    return np.load(topic.path)


CMAP = {
    "topic": "/vbi/displacement",
    "block_size": 64,
    "channels": {
        "laser_1": {"source": "ILD1", "units": "mm", "position": 0.8},
        "laser_2": {"source": "ILD2", "scale": 2.5, "offset": -1.0, "units": "mm"},
    },
}


def check_values(z, t, a, b, t0_ns=0):
    assert z["columns.displacement"].tolist() == ["laser_1", "laser_2"]
    assert np.max(np.abs((z["time_ns"] - t0_ns) * 1e-9 - t)) <= TIME_TOL
    assert np.allclose(z["displacement"][:, 0], a * 1e-3, rtol=RTOL, atol=0, equal_nan=True)
    assert np.allclose(z["displacement"][:, 1], (b * 2.5 - 1.0) * 1e-3, rtol=RTOL, atol=0, equal_nan=True)


def test_import_controldesk_mat(tmp_path, block_store):
    t, a, b = source_signals()
    names = {'"Model Root"/"Sensors"/"ILD1"/"Out1"': a, '"Model Root"/"Sensors"/"ILD2"': b}
    src = tmp_path / "run7.mat"
    write_controldesk_mat(src, t, names, {k: "mm" for k in names})
    data = read_controldesk_mat(src)
    assert np.array_equal(data.time, t) and len(data.signals) == 2
    cmap = dict(CMAP, channels={
        "laser_1": {"source": "Model Root/Sensors/ILD1/Out1", "position": 0.8},  # unit: mm
        "laser_2": {"source": "ILD2", "scale": 2.5, "offset": -1.0}})
    t0 = 1_690_000_000_123_456_789
    res = import_recording(src, tmp_path / "bag", cmap, typestore=block_store, t0_ns=t0)
    assert res.n_samples == len(t) and res.n_blocks == -(-len(t) // 64) and res.gaps == 0
    assert res.sample_period == pytest.approx(1 / FS, rel=1e-12)
    z = read_bag_samples(tmp_path / "bag", tmp_path)
    check_values(z, t, a, b, t0)
    assert (z["status"] == 0).all()
    assert z["time_ns"][0] == t0
    assert "run7.mat" in format_import(res)


def test_import_mdf4(tmp_path, block_store):
    asammdf = pytest.importorskip("asammdf")
    t, a, b = source_signals(seed=1)
    start = dt.datetime(2023, 5, 4, 10, 31, 7, 250000, tzinfo=dt.timezone.utc)
    mdf = asammdf.MDF(version="4.10")
    mdf.header.start_time = start
    mdf.append([asammdf.Signal(a, t, name="ILD1", unit="mm"),
                asammdf.Signal(b, t, name="ILD2", unit="V")], comment="rig")
    src = tmp_path / "run.mf4"
    mdf.save(str(src), overwrite=True)
    mdf.close()
    res = import_recording(src, tmp_path / "bag", CMAP, typestore=block_store)
    t0 = int(start.timestamp()) * 10**9 + 250_000_000
    assert res.t0_ns == t0 and res.t0_origin == "file start time"
    check_values(read_bag_samples(tmp_path / "bag", tmp_path), t, a, b, t0)


def test_import_csv_german_locale_with_gaps_and_dropouts(tmp_path, block_store):
    t, a, b = source_signals(n=900, seed=2)
    t = t.copy()
    t[500:] += 0.25                     # acquisition paused: a gap in the time base
    a = a.copy()
    a[[10, 11, 600]] = np.nan           # missing samples
    lines = ["# exported by LabVIEW", "Zeit;ILD1;ILD2"]
    for row in zip(t, a, b):
        lines.append(";".join("" if np.isnan(v) else repr(float(v)).replace(".", ",")
                              for v in row))
    src = tmp_path / "run.csv"
    src.write_text("\n".join(lines) + "\n")
    cmap = dict(CMAP, csv={"delimiter": ";", "decimal": ","}, time={"source": "Zeit"})
    res = import_recording(src, tmp_path / "bag", cmap, typestore=block_store, block_size=None)
    assert res.gaps == 1 and res.dropouts == 3
    z = read_bag_samples(tmp_path / "bag", tmp_path)
    check_values(z, t, a, b)
    assert z["status"][[10, 11, 600], 0].tolist() == [9, 9, 9]
    assert z["status"].sum() == 27
    assert np.isnan(z["displacement"][[10, 11, 600], 0]).all()


def test_channel_map_from_yaml_file(tmp_path):
    path = tmp_path / "map.yaml"
    path.write_text("channels:\n  laser_1: {source: a, units: um, scale: 2}\n"
                    "time: {source: t, units: ms}\nframe_id: track\n")
    cmap = load_channel_map(path)
    assert cmap.channels[0].units == "um" and cmap.channels[0].scale == 2.0
    assert cmap.time.units == "ms" and cmap.frame_id == "track"
    with pytest.raises(ImportFormatError, match="unknown unit"):
        load_channel_map({"channels": {"x": {"source": "a", "units": "furlong"}}})
    with pytest.raises(ImportFormatError, match="channels"):
        load_channel_map({"topic": "/x"})


def test_import_errors(tmp_path, block_store):
    t, a, b = source_signals(n=100)
    src = tmp_path / "run.mat"
    write_controldesk_mat(src, t, {"ILD1": a, "ILD2": b}, {"ILD1": "mm", "ILD2": "V"})
    with pytest.raises(ImportFormatError, match="ILD9.*not found.*ILD1"):
        import_recording(src, tmp_path / "b1", {"channels": {"x": {"source": "ILD9"}}},
                         typestore=block_store)
    with pytest.raises(MissingMessageTypeError, match="vbi_msgs/msg/DisplacementBlock"):
        import_recording(src, tmp_path / "b2", CMAP, typestore=load_typestore(False))
    scipy.io.savemat(str(tmp_path / "plain.mat"), {"a": np.arange(3)})
    with pytest.raises(ImportFormatError, match="X and Y"):
        import_recording(tmp_path / "plain.mat", tmp_path / "b3", CMAP, typestore=block_store)
