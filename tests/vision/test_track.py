"""``scopepilot track`` end to end: CSV schema and content, overlay video, bad input, aborts."""

import csv
import math

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.control.speed_profile import SpeedProfile
from scopepilot.control.space_vector import SpaceVectorParams
from scopepilot.vision import SYNTHETIC_MODEL, TipPipeline, load_detector
from scopepilot.vision.sources import open_source
from scopepilot.vision.synthetic import render_frame
from scopepilot.vision.track_csv import COLUMNS
from scopepilot.vision.tracker import run_track

SYN = str(SYNTHETIC_MODEL)  # these tests run on generated frames: the detector trained on them

runner = CliRunner()
PREFIX = "frame,time_s,n_tips,tip_index,class_id,class_name,confidence,u_px,v_px".split(",")


def _write_video(path, frames, fps=30.0):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (640, 480))
    assert w.isOpened()
    for f in frames:
        w.write(f)
    w.release()


def _text(res):
    return " ".join(res.output.split())  # rich wraps long messages


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def video(tmp_path_factory, frames):
    p = tmp_path_factory.mktemp("vid") / "in.mp4"
    blank = np.full((480, 640, 3), (50, 60, 150), np.uint8)  # tissue only: no tip
    _write_video(p, [f.image for f in frames[:6]] + [blank])
    return p


def test_track_video_writes_csv_and_annotated_video(tmp_path, video):
    out, tips = tmp_path / "a.mp4", tmp_path / "t.csv"
    res = runner.invoke(app, ["track", "--model", SYN, str(video), "--out", str(out), "--csv", str(tips),
                              "--r", "40", "--R", "150", "--vmax", "0.1"])
    assert res.exit_code == 0, res.output
    header = tips.read_text().splitlines()[0].split(",")
    assert header[: len(PREFIX)] == PREFIX and tuple(header) == COLUMNS
    rows = _rows(tips)
    assert sorted({int(r["frame"]) for r in rows}) == list(range(7))
    last = [r for r in rows if r["frame"] == "6"]
    assert len(last) == 1 and last[0]["n_tips"] == "0" and last[0]["u_px"] == "" and last[0]["status"] == "no_tips"
    assert last[0]["cmd_speed_m_s"] == "0.000000"
    prof = SpeedProfile(r_px=40, R_px=150, v_max=0.1)
    for fr in range(6):
        rs = [r for r in rows if r["frame"] == str(fr)]
        assert all(int(r["n_tips"]) == len(rs) for r in rs) and len(rs) >= 1
        r0 = rs[0]
        if r0["track_u_px"]:
            # the commanded speed is V_s(d) of the tracking point, the direction is unit, and its
            # image-plane part points from the centre towards the tracking point
            d = math.hypot(float(r0["track_u_px"]) - 320, float(r0["track_v_px"]) - 240)
            assert float(r0["track_d_px"]) == pytest.approx(d, abs=1e-3)
            assert float(r0["cmd_speed_m_s"]) == pytest.approx(prof.speed(d), abs=1e-6)
            dvec = np.array([float(r0[c]) for c in ("cmd_dir_x", "cmd_dir_y", "cmd_dir_z")])
            if d > 40:
                assert np.linalg.norm(dvec) == pytest.approx(1.0, abs=1e-5)
                off = np.array([float(r0["track_u_px"]) - 320, float(r0["track_v_px"]) - 240])
                assert np.dot(dvec[:2], off) > 0 and dvec[2] < 0
    cap = cv2.VideoCapture(str(out))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 7
    cap.release()


def test_tips_in_csv_match_generated_truth(tmp_path, frames):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:03d}.png"), f.image)
    tips = tmp_path / "t.csv"
    res = runner.invoke(app, ["track", "--model", SYN, str(folder), "--csv", str(tips)])
    assert res.exit_code == 0, res.output
    rows = [r for r in _rows(tips) if r["n_tips"] != "0"]
    errs = []
    for i, f in enumerate(frames):
        found = [(float(r["u_px"]), float(r["v_px"])) for r in rows if int(r["frame"]) == i]
        for t in f.instruments:
            if t.clean and found:
                errs.append(min(math.hypot(u - t.tip_uv[0], v - t.tip_uv[1]) for u, v in found))
    assert len(errs) >= 15
    assert np.median(errs) <= 2.0  # the detected box (how much shaft it holds), not Algorithm B, limits this


def test_corrupt_and_unreadable_frames_are_recorded_not_fatal(tmp_path, frames):
    folder = tmp_path / "imgs"
    folder.mkdir()
    cv2.imwrite(str(folder / "000.png"), frames[0].image)
    (folder / "001.png").write_bytes(b"\x89PNG broken")
    cv2.imwrite(str(folder / "002.png"), frames[1].image)
    tips = tmp_path / "t.csv"
    res = runner.invoke(app, ["track", "--model", SYN, str(folder), "--csv", str(tips)])
    assert res.exit_code == 0, res.output
    rows = _rows(tips)
    bad = [r for r in rows if r["frame"] == "1"]
    assert len(bad) == 1 and bad[0]["n_tips"] == "0" and bad[0]["status"].startswith("bad_frame")
    assert "001.png" in bad[0]["status"]
    assert any(r["frame"] == "2" and r["n_tips"] != "0" for r in rows)


@pytest.mark.parametrize("make, msg", [
    (lambda p: p.write_bytes(b"not a video at all" * 100), "could not be opened"),
    (lambda p: None, "not found"),
])
def test_unreadable_or_missing_video_is_a_clear_error(tmp_path, make, msg):
    p = tmp_path / "clip.mp4"
    make(p)
    res = runner.invoke(app, ["track", "--model", SYN, str(p), "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 2 and msg in _text(res)


def test_missing_or_wrong_model_is_a_clear_error(tmp_path, video):
    res = runner.invoke(app, ["track", str(video), "--model", str(tmp_path / "x.onnx"), "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 2 and "not found" in _text(res)
    wrong = tmp_path / "w.onnx"
    wrong.write_text("garbage")
    res = runner.invoke(app, ["track", str(video), "--model", str(wrong), "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 2 and "could not be loaded" in _text(res)


class _AbortAfter:
    """Wraps the real detector and raises on the n-th call (a user abort mid-video)."""

    def __init__(self, det, n):
        self.det, self.n, self.calls = det, n, 0
        self.class_names = det.class_names

    def detect(self, img):
        self.calls += 1
        if self.calls > self.n:
            raise KeyboardInterrupt
        return self.det.detect(img)


def test_abort_mid_video_keeps_the_rows_already_computed(tmp_path, video):
    tips = tmp_path / "t.csv"
    pipe = TipPipeline(_AbortAfter(load_detector(SYNTHETIC_MODEL), 3))
    with pytest.raises(KeyboardInterrupt):
        run_track(open_source(str(video)), pipe, tips, tmp_path / "a.mp4", SpaceVectorParams(), math.radians(70))
    assert sorted({int(r["frame"]) for r in _rows(tips)}) == [0, 1, 2]


def test_config_file_sets_algorithm_b_fusion_and_speed(tmp_path, frames):
    folder = tmp_path / "imgs"
    folder.mkdir()
    dim = np.clip(frames[2].image.astype(float) * 0.6, 0, 255).astype(np.uint8)  # light change
    cv2.imwrite(str(folder / "000.png"), dim)
    cfg = tmp_path / "c.yaml"
    rows = {}
    for name, ab in (("fixed", "fixed"), ("otsu", "otsu")):
        cfg.write_text(
            "perception:\n"
            f"  algorithm_b: {{threshold: {ab}}}\n"
            "  fusion: {confidence_floor: 0.0, class_weights: {scissors: 0.0}}\n"
            "space_vector:\n  profile: {kind: linear, r_px: 10, R_px: 400, v_max: 0.05}\n")
        tips = tmp_path / f"{name}.csv"
        res = runner.invoke(app, ["track", "--model", SYN, str(folder), "--csv", str(tips), "--config", str(cfg)])
        assert res.exit_code == 0, res.output
        rows[name] = _rows(tips)
    assert all(r["low_quality"] == "1" for r in rows["fixed"])  # the dim metal falls under tr_min
    assert all(r["low_quality"] == "0" for r in rows["otsu"])
    # scissors carry no weight: the tracking point is the confidence-weighted mean of the graspers
    tips = rows["otsu"]
    graspers = [r for r in tips if r["class_name"] == "grasper"]
    if not graspers:
        assert tips[0]["track_u_px"] == "" and tips[0]["cmd_speed_m_s"] == "0.000000"
    else:
        w = np.array([float(r["confidence"]) for r in graspers])
        u = np.array([float(r["u_px"]) for r in graspers])
        assert float(tips[0]["track_u_px"]) == pytest.approx(float(w @ u / w.sum()), abs=2e-3)
        d = float(tips[0]["track_d_px"])
        assert float(tips[0]["cmd_speed_m_s"]) == pytest.approx(0.05 * min(max((d - 10) / 390, 0), 1), abs=1e-6)


def test_invalid_config_is_a_clear_error(tmp_path, video):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("perception:\n  algorithm_b: {k_size: 4}\n")
    res = runner.invoke(app, ["track", "--model", SYN, str(video), "--csv", str(tmp_path / "t.csv"), "--config", str(cfg)])
    assert res.exit_code == 2 and "k_size must be odd" in _text(res)


def test_truncated_video_keeps_the_frames_read_and_records_the_failure(tmp_path, frames):
    src = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(src), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    for f in frames[:10]:
        w.write(f.image)
    w.release()
    data = src.read_bytes()
    src.write_bytes(data[: int(len(data) * 0.55)])  # a copy cut short: the index promises 10 frames
    tips = tmp_path / "t.csv"
    res = runner.invoke(app, ["track", "--model", SYN, str(src), "--csv", str(tips), "--out", str(tmp_path / "a.mp4")])
    assert res.exit_code == 0, res.output
    rows = _rows(tips)
    last = int(rows[-1]["frame"])
    assert 1 <= last < 10
    assert rows[-1]["n_tips"] == "0" and "corrupt or truncated" in rows[-1]["status"]
    assert all(r["status"] in ("ok", "no_tips") for r in rows if int(r["frame"]) < last)
    assert sorted({int(r["frame"]) for r in rows}) == list(range(last + 1))


def test_tips_mode_commands_the_weighted_sum_over_tips(tmp_path, frames):
    from scopepilot.camera.pinhole import PinholeCamera
    from scopepilot.control.space_vector import directions

    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"{i}.png"), frames[i].image)
    tips = tmp_path / "t.csv"
    cfg = tmp_path / "c.yaml"
    cfg.write_text("space_vector:\n  weighting: priority\n  profile: {r_px: 30, R_px: 250, v_max: 0.1}\n")
    res = runner.invoke(app, ["track", "--model", SYN, str(folder), "--csv", str(tips), "--mode", "tips", "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    cam = PinholeCamera.from_hfov(640, 480, math.radians(70))
    prof = SpeedProfile(r_px=30, R_px=250, v_max=0.1)
    checked = 0
    for fr in range(3):
        rs = [r for r in _rows(tips) if r["frame"] == str(fr) and r["u_px"]]
        used = [r for r in rs if float(r["confidence"]) >= 0.25]  # the fusion's confidence floor
        if not used:
            continue
        uv = np.array([[float(r["u_px"]), float(r["v_px"])] for r in used])
        gamma = np.array([float(r["confidence"]) for r in used])
        gamma /= gamma.sum()
        d = np.hypot(uv[:, 0] - 320, uv[:, 1] - 240)
        v = (gamma * prof.speeds(d)) @ directions(cam.backproject(uv, 1.0))
        assert float(rs[0]["cmd_speed_m_s"]) == pytest.approx(np.linalg.norm(v), abs=2e-5)
        if np.linalg.norm(v) > 0:
            got = np.array([float(rs[0][c]) for c in ("cmd_dir_x", "cmd_dir_y", "cmd_dir_z")])
            assert got == pytest.approx(v / np.linalg.norm(v), abs=1e-4)
        checked += 1
    assert checked >= 2


def test_missing_camera_is_a_clear_error(tmp_path):
    res = runner.invoke(app, ["track", "--model", SYN, "9", "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 2 and "camera 9 could not be opened" in _text(res)


def test_unwritable_output_video_is_refused_before_any_work(tmp_path, video):
    tips = tmp_path / "t.csv"
    blocker = tmp_path / "file"
    blocker.write_text("a file where a folder should be")
    res = runner.invoke(app, ["track", "--model", SYN, str(video), "--csv", str(tips), "--out", str(blocker / "a.mp4")])
    assert res.exit_code == 2 and "--out" in _text(res) and "which is a file" in _text(res)
    assert not tips.exists()


def test_a_video_that_fails_mid_run_keeps_the_rows(tmp_path, video):
    # what `track` checks up front can still fail later (a disk that fills, a folder removed):
    # run_track raises and the CSV holds the rows computed before
    tips = tmp_path / "t.csv"
    blocker = tmp_path / "file"
    blocker.write_text("a file where a folder should be")
    with pytest.raises(OSError):
        run_track(open_source(str(video)), TipPipeline(load_detector(SYNTHETIC_MODEL)), tips, blocker / "a.mp4",
                  SpaceVectorParams(), math.radians(70))
    assert len(_rows(tips)) >= 1


class _ScriptedPipeline:
    """A pipeline whose detector finds the given tips, frame after frame (Eq. 14 as shipped)."""

    def __init__(self, script):
        from scopepilot.vision.pipeline import PerceptionConfig

        self.script = iter(script)
        self.config = PerceptionConfig()

    def process(self, image):
        from scopepilot.vision.algorithm_b import TipEstimate
        from scopepilot.vision.detection import Detection
        from scopepilot.vision.fusion import fuse
        from scopepilot.vision.pipeline import FrameResult

        tips = [TipEstimate(Detection(u, v, 30, 30, c, 0, "grasper"), u, v, False, 200.0) for u, v, c in next(self.script)]
        return FrameResult([t.detection for t in tips], tips, fuse(tips, self.config.fusion))


def _scripted_run(tmp_path, script, tracks, mode="fused"):
    from scopepilot.vision.tip_tracks import TipTracks  # noqa: F401  (the type of `tracks`)

    folder = tmp_path / "imgs"
    folder.mkdir(exist_ok=True)
    for i in range(len(script)):
        cv2.imwrite(str(folder / f"{i:03d}.png"), np.full((480, 640, 3), 90, np.uint8))
    out = tmp_path / f"t{len(list(tmp_path.glob('*.csv')))}.csv"
    params = SpaceVectorParams(profile={"kind": "linear", "r_px": 10, "R_px": 400, "v_max": 0.05})
    summary = run_track(open_source(str(folder), fps=30.0), _ScriptedPipeline(script), out, None, params,
                        math.radians(70), mode, tracks=tracks)
    rows = _rows(out)
    return summary, {int(r["frame"]): r for r in rows}


# two tips, then the second missed for two frames (0.067 s < hold_s), then both again
_BOTH = [(200.0, 200.0, 0.9), (400.0, 300.0, 0.6)]
_MISSED = [_BOTH] * 3 + [[_BOTH[0]]] * 2 + [_BOTH]


def test_a_missed_tip_is_held_in_the_tracking_point_and_marked_in_the_csv(tmp_path):
    from scopepilot.vision.tip_tracks import TipTrackConfig, TipTracks

    both_u = (0.9 * 200 + 0.6 * 400) / 1.5
    both_v = (0.9 * 200 + 0.6 * 300) / 1.5
    summary, held = _scripted_run(tmp_path, _MISSED, TipTracks(TipTrackConfig(hold_s=0.3)))
    _, seed = _scripted_run(tmp_path, _MISSED, None)
    for f in (3, 4):
        # the seed's point jumps onto the one tip found; the held tip keeps it between both
        assert float(seed[f]["track_u_px"]) == pytest.approx(200.0, abs=1e-3) and seed[f]["n_held"] == "0"
        assert float(held[f]["track_u_px"]) == pytest.approx(both_u, abs=1e-3)
        assert float(held[f]["track_v_px"]) == pytest.approx(both_v, abs=1e-3)
        assert held[f]["n_held"] == "1" and held[f]["n_tips"] == "1"  # rows stay the detections
        d = math.hypot(both_u - 320, both_v - 240)
        assert float(held[f]["cmd_speed_m_s"]) == pytest.approx(0.05 * (d - 10) / 390, abs=1e-6)
    for f in (0, 1, 2, 5):
        assert float(held[f]["track_u_px"]) == pytest.approx(both_u, abs=1e-3) and held[f]["n_held"] == "0"
    assert summary.frames_with_held == 2


def test_no_hold_and_no_merge_is_the_seed_and_a_long_miss_is_dropped(tmp_path):
    from scopepilot.vision.tip_tracks import TipTrackConfig, TipTracks

    long_miss = [_BOTH] * 3 + [[_BOTH[0]]] * 12
    _, seed = _scripted_run(tmp_path, long_miss, None, mode="tips")
    _, off = _scripted_run(tmp_path, long_miss, TipTracks(TipTrackConfig(hold_s=0.0, merge_px=0.0)), mode="tips")
    _, held = _scripted_run(tmp_path, long_miss, TipTracks(TipTrackConfig(hold_s=0.2)), mode="tips")
    cols = ("track_u_px", "track_v_px", "cmd_dir_x", "cmd_dir_y", "cmd_dir_z", "cmd_speed_m_s")
    for f in seed:
        assert all(float(off[f][c]) == pytest.approx(float(seed[f][c]), abs=1e-6) for c in cols)
    # held for 0.2 s (6 frames at 30 Hz after the last sighting at frame 2), then dropped
    assert [int(held[f]["n_held"]) for f in range(3, 15)] == [1] * 6 + [0] * 6
    assert float(held[14]["track_u_px"]) == pytest.approx(200.0, abs=1e-3)


def test_a_tip_found_twice_counts_once(tmp_path):
    from scopepilot.vision.tip_tracks import TipTracks

    twice = [[(200.0, 200.0, 0.9), (206.0, 203.0, 0.5), (400.0, 300.0, 0.9)]]  # one tip boxed blade by blade
    _, seed = _scripted_run(tmp_path, twice, None)
    _, merged = _scripted_run(tmp_path, twice, TipTracks())
    assert float(merged[0]["track_u_px"]) == pytest.approx(300.0, abs=1e-3)  # the two tips, equally weighted
    assert float(seed[0]["track_u_px"]) == pytest.approx((0.9 * 200 + 0.5 * 206 + 0.9 * 400) / 2.3, abs=1e-3)


def test_invalid_tracks_config_is_a_clear_error(tmp_path, video):
    cfg = tmp_path / "c.yaml"
    for text, msg in (("tracks: {hold: 0.2}\n", "unknown key(s) ['hold']"),
                      ("tracks: {merge_px: 50}\n", "tracks.merge_px: must be in [0, gate_px"),
                      ("tracks: {hold_s: fast}\n", "tracks.hold_s")):
        cfg.write_text(text)
        res = runner.invoke(app, ["track", "--model", SYN, str(video), "--csv", str(tmp_path / "t.csv"), "--config", str(cfg)])
        assert res.exit_code == 2 and msg in _text(res), (text, res.output)
    res = runner.invoke(app, ["track", "--model", SYN, str(video), "--csv", str(tmp_path / "t.csv"), "--hold", "9"])
    assert res.exit_code == 2 and "--hold: must be in [0, 5] s" in _text(res)
