"""`vbi report` on a bag built here from a simulated run with known differences.

The "measured" stream is the model's displacement plus noise; the "prediction" is the same
history delayed by a known lag and scaled by a known factor, so the report's lag, peak ratio
and RMS error have exact references."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vbi_ros.bags import BagWriter, load_typestore
from vbi_ros.model import simulate
from vbi_ros.paths import scenario_path

REPO = Path(__file__).resolve().parents[2]
FS = 1500.0
LAG = 0.020          # s, the prediction lags the measurement by 30 samples
SCALE = 1.03


def _header(store, t):
    T = store.types["builtin_interfaces/msg/Time"]
    H = store.types["std_msgs/msg/Header"]
    ns = int(round(t * 1e9))
    return H(stamp=T(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="plate")


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    run = simulate(scenario_path("one_car_low_speed"))
    t_model = run.t
    t = np.arange(0.0, t_model[-1], 1.0 / FS)
    truth = np.column_stack([np.interp(t, t_model, run.displacement[:, j]) for j in range(4)])
    rng = np.random.default_rng(3)
    measured = truth + rng.normal(0.0, 5e-6, truth.shape)      # 5 um noise (the sensor's ~0.1 % of 10 mm)
    predicted = SCALE * np.column_stack([np.interp(t - LAG, t_model, run.displacement[:, j]) for j in range(4)])
    store = load_typestore(REPO / "msg_schemas" / "msg")
    D = store.types["vbi_msgs/msg/DisplacementBlock"]
    P = store.types["vbi_msgs/msg/Prediction"]
    E = store.types["vbi_msgs/msg/RunEvent"]
    S = store.types["vbi_msgs/msg/SpeedEstimate"]
    T = store.types["builtin_interfaces/msg/Time"]
    names = ["D1", "D2", "D3", "D4"]
    pos = np.array([0.45, 1.35, 2.25, 3.15])
    base = 1000.0
    path = tmp_path_factory.mktemp("bags") / "run"
    w = BagWriter(path, typestore=store)
    w.open()
    w.add_topic("/rig/displacement", "vbi_msgs/msg/DisplacementBlock")
    w.add_topic("/rig/prediction", "vbi_msgs/msg/Prediction")
    w.add_topic("/rig/run_events", "vbi_msgs/msg/RunEvent")
    w.add_topic("/rig/speed_estimate", "vbi_msgs/msg/SpeedEstimate")
    blk = 30
    for k in range(0, t.size - blk, blk):
        tk = base + t[k]
        d = D(header=_header(store, tk), sequence=k // blk, first_sample_index=k, sample_period=1 / FS,
              channel_names=names, positions=pos, n_samples=blk,
              displacement=measured[k:k + blk].ravel(), status=np.zeros(blk * 4, np.uint8))
        w.write("/rig/displacement", store.serialize_cdr(d, D.__msgtype__), int(tk * 1e9))
        p = P(header=_header(store, tk), sequence=k // blk, revision=0, first_sample_index=k,
              sample_period=1 / FS, n_samples=blk, point_names=names, positions=pos,
              displacement=predicted[k:k + blk].ravel(), car_indices=np.zeros(1, np.uint32),
              axle_car=np.zeros(2, np.uint32), axle_force=np.zeros(2 * blk), axle_contact=np.ones(2 * blk, np.uint8),
              car_heave=np.zeros(blk), car_pitch=np.zeros(blk), n_modes=0, modal_coordinates=np.zeros(0))
        w.write("/rig/prediction", store.serialize_cdr(p, P.__msgtype__), int(tk * 1e9))
    t_on, t_off = base + 0.0, base + run.summary["time_last_exit_s"]
    for ev, te in ((2, t_on), (3, t_off)):
        e = E(header=_header(store, te), event=ev, car_index=0, run_id="r1", detail="")
        w.write("/rig/run_events", store.serialize_cdr(e, E.__msgtype__), int(te * 1e9))
    s = S(header=_header(store, t_off), car_index=0, direction=1, t_ref=T(sec=int(base), nanosec=0), v0=1.171,
          a=-0.07137, covariance=np.zeros(4), speed=1.0, position=3.6, inlier_fraction=0.8, n_samples_used=1000,
          valid=True, extrapolating=False, note="")
    w.write("/rig/speed_estimate", store.serialize_cdr(s, S.__msgtype__), int(t_off * 1e9))
    w.close()
    return path, truth, measured, predicted


def test_report_metrics_against_the_constructed_differences(bag, tmp_path):
    path, truth, measured, predicted = bag
    out = tmp_path / "report"
    p = subprocess.run([sys.executable, "-m", "vbi_ros.cli", "report", str(path), "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in s["sensors"]] == ["D1", "D2", "D3", "D4"]
    for j, r in enumerate(s["sensors"]):
        # lag found by cross-correlation: within one sample (0.67 ms) of the constructed 20 ms
        assert r["lag_s"] == pytest.approx(LAG, abs=1.0 / FS)
        # peak ratio: the prediction is the truth scaled by 1.03 (shifted, so its peak is the
        # same value); the measured peak carries noise of 5 um on ~1.3 mm: +-1 %
        assert r["peak_ratio"] == pytest.approx(SCALE, rel=0.01)
        # RMS error relative to the peak, computed here independently on the same samples
        ref = np.sqrt(np.mean((predicted[:, j] - measured[:, j]) ** 2)) / np.max(np.abs(measured[:, j]))
        assert r["rms_error_rel_peak"] == pytest.approx(ref, rel=0.02)   # last partial block is not in the bag
        assert r["correlation"] > 0.9
    # DAF at the mid-spans: measured ~1 at this low speed ratio (0.03)
    assert all(0.9 < d["daf_measured"] < 1.1 for d in s["daf"])
    for name in ("displacement.png", "residuals.png", "spectrum_D1.png", "summary.md"):
        assert (out / name).stat().st_size > 1000
    md = (out / "summary.md").read_text()
    assert "RMS error / peak" in md and "DAF" in md
    # the driving frequency v/(2l) is marked: thesis: 0.58 Hz for this run's mean speed
    assert s["marks_hz"]["f_d = v/(2l)"] == pytest.approx(0.58, abs=0.02)
