"""Virtual KITTI 2: synthetic scene -> native VKITTI2 layout -> converter (through the real driver) ->
shards, against the synthetic ground truth; cross-checks with the dataset's own flow PNGs; failures
reported per scene; resume and kill-and-rerun give the same shards.

The native-layout tests decode what the writer wrote by hand (Euler angles composed with the explicit
R = Ry Rx Rz product that DynOSAM's loader writes out, row-major world-to-camera extrinsics, centimetre
depth, palette indices read with PIL), independently of the converter's code.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from convert_testlib import convert_cmd, kill_after_first_scene_then_resume, run_cli, shard_hashes
from PIL import Image

from datagen import convert, geometry, validate
from datagen.converters.common import resize_nearest
from datagen.converters.vkitti2 import (
    VKITTI2Converter,
    VKITTI2Options,
    decode_optical_flow,
    decode_scene_flow,
    euler_yxz_to_rotmat,
)
from datagen.format import MASK_DYNAMIC, MASK_SKY, MASK_VALID, iter_clips
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.vkitti2 import BASELINE_M, rotmat_to_euler_yxz, write_vkitti2

W, H, T, FPS = 128, 48, 6, 10.0
OUT_W, OUT_H = 64, 24  # --max-side 64: the round trip exercises the resize
SCENES = {"Scene01/clone": 11, "Scene01/fog": 12, "Scene02/clone": 13}


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    """Three variations; returns (root, {scene id: (synthetic scene, written)})."""
    root = tmp_path_factory.mktemp("vk") / "root"
    out = {}
    for sid, seed in SCENES.items():
        sc = generate_scene(
            SceneConfig(
                seed=seed,
                width=W,
                height=H,
                num_frames=T,
                fps=FPS,
                num_rigid=3,
                num_nonrigid=0,
                tracks_per_object=0,
                static_tracks=0,
            ),
            name=sid,
        )
        out[sid] = (sc, write_vkitti2(sc, root, *sid.split("/")))
    return root, out


def _args(root, out, *extra):
    return ["--dataset", "vkitti2", "--root", str(root), "--out", str(out), "--no-progress", *extra]


@pytest.fixture(scope="module")
def converted(native, tmp_path_factory):
    root, _ = native
    out = tmp_path_factory.mktemp("vk_out") / "out"
    assert convert.run(_args(root, out, "--max-side", str(OUT_W), "--clip-length", "3")) == 0
    clips = [c for s in sorted((out / "shards").glob("*.tar")) for c in iter_clips(s)]
    return out, clips


def _rows(path):
    lines = Path(path).read_text().splitlines()
    return lines[0].split(), [ln.split() for ln in lines[1:] if ln.strip()]


def _Ry_Rx_Rz_by_hand(y, x, z):
    """The explicit product Ry(y) Rx(x) Rz(z) as DynOSAM writes it out for VKITTI2's pose.txt."""
    cy, sy, cx, sx, cz, sz = np.cos(y), np.sin(y), np.cos(x), np.sin(x), np.cos(z), np.sin(z)
    return np.array(
        [
            [cy * cz + sy * sx * sz, -cy * sz + sy * sx * cz, sy * cx],
            [cx * sz, cx * cz, -sx],
            [-sy * cz + cy * sx * sz, sy * sz + cy * sx * cz, cy * cx],
        ]
    )


# ---------------------------------------------------------------------------------------------------
# Native layout (decoded by hand)
# ---------------------------------------------------------------------------------------------------


def test_euler_convention_round_trips():
    rng = np.random.default_rng(0)
    for _ in range(50):
        y, x, z = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        R = _Ry_Rx_Rz_by_hand(y, x, z)
        np.testing.assert_allclose(euler_yxz_to_rotmat(y, x, z), R, atol=1e-12)
        np.testing.assert_allclose(_Ry_Rx_Rz_by_hand(*rotmat_to_euler_yxz(R)), R, atol=1e-12)


def test_written_cameras_poses_and_encodings(native):
    root, scenes = native
    sc, written = scenes["Scene01/clone"]
    d = written.dir
    # extrinsic.txt: row-major world-to-camera; Camera_1 sits 0.532725 m to Camera_0's right
    header, rows = _rows(d / "extrinsic.txt")
    assert header[:6] == ["frame", "cameraID", "r1,1", "r1,2", "r1,3", "t1"] and len(rows) == 2 * T
    E = {(int(r[0]), int(r[1])): np.array(r[2:], float).reshape(4, 4) for r in rows}
    for t in range(T):
        np.testing.assert_allclose(np.linalg.inv(E[(t, 0)]), sc.world_from_cam[t], atol=1e-9)
        right_in_left = E[(t, 0)] @ np.linalg.inv(E[(t, 1)])
        np.testing.assert_allclose(right_in_left[:3, 3], [BASELINE_M, 0, 0], atol=1e-9)
    # pose.txt: world_from_object = [Ry Rx Rz | world_space_XYZ]; camera space = cam_from_world @ that
    header, rows = _rows(d / "pose.txt")
    col = {n: i for i, n in enumerate(header)}
    assert len(rows) > 0
    for r in rows:
        t, c, track = int(r[0]), int(r[1]), int(r[2])
        v = lambda n: float(r[col[n]])  # noqa: E731
        R_w = _Ry_Rx_Rz_by_hand(v("rotation_world_space_y"), v("rotation_world_space_x"), v("rotation_world_space_z"))
        truth = sc.instance_poses[track + 1][t]
        np.testing.assert_allclose(R_w, truth[:3, :3], atol=1e-9)
        np.testing.assert_allclose(
            [v("world_space_X"), v("world_space_Y"), v("world_space_Z")], truth[:3, 3], atol=1e-9
        )
        R_c = _Ry_Rx_Rz_by_hand(
            v("rotation_camera_space_y"), v("rotation_camera_space_x"), v("rotation_camera_space_z")
        )
        cfo = E[(t, c)] @ truth
        np.testing.assert_allclose(R_c, cfo[:3, :3], atol=1e-9)
        np.testing.assert_allclose(
            [v("camera_space_X"), v("camera_space_Y"), v("camera_space_Z")], cfo[:3, 3], atol=1e-9
        )
    # depth: uint16 centimetres, 65535 = sky; instance ids: palette indices (trackID + 1) read with PIL
    for c, cam in enumerate(written.cameras):
        for t in (0, T - 1):
            raw = cv2.imread(str(d / f"frames/depth/Camera_{c}/depth_{t:05d}.png"), cv2.IMREAD_UNCHANGED)
            assert raw.dtype == np.uint16
            sky = cam.depth_z[t] <= 0
            assert np.all(raw[sky] == 65535)
            np.testing.assert_allclose(raw[~sky] / 100.0, cam.depth_z[t][~sky], atol=0.005 + 1e-6)
            with Image.open(d / f"frames/instanceSegmentation/Camera_{c}/instancegt_{t:05d}.png") as im:
                assert im.mode == "P"
                np.testing.assert_array_equal(np.array(im), np.where(sky, 0, cam.inst[t]))


def test_flow_pngs_decode_to_the_analytic_motion(native):
    """forwardFlow and forwardSceneFlow decode (with the converter's decoders) to the analytic optical
    flow and egocentric scene flow, computed here from the synthetic model by hand."""
    _, scenes = native
    sc, written = scenes["Scene01/clone"]
    d = written.dir
    for c, cam in enumerate(written.cameras):
        K = cam.K_pix
        for t in range(T - 1):
            flow_w, valid = sc.model.scene_flow(t, t + 1, cam.depth_z[t], cam.inst[t], cam.world_from_cam[t], K)
            rows, cols = np.nonzero(valid)
            z = cam.depth_z[t][rows, cols].astype(np.float64)
            p = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], 1)
            A, B = cam.world_from_cam[t], cam.world_from_cam[t + 1]
            Xw = p @ A[:3, :3].T + A[:3, 3]
            p2 = (Xw + flow_w[rows, cols] - B[:3, 3]) @ B[:3, :3]
            sf = decode_scene_flow(
                cv2.imread(str(d / f"frames/forwardSceneFlow/Camera_{c}/sceneFlow_{t:05d}.png"), cv2.IMREAD_UNCHANGED)
            )
            np.testing.assert_allclose(sf[rows, cols], p2 - p, atol=10.0 / 65535 + 1e-9)  # half a step = 1.5e-4 m
            of, of_valid = decode_optical_flow(
                cv2.imread(str(d / f"frames/forwardFlow/Camera_{c}/flow_{t:05d}.png"), cv2.IMREAD_UNCHANGED)
            )
            u2 = K[0, 0] * p2[:, 0] / p2[:, 2] + K[0, 2]
            v2 = K[1, 1] * p2[:, 1] / p2[:, 2] + K[1, 2]
            assert of_valid[rows, cols].all() and not of_valid[~valid].any()
            np.testing.assert_allclose(of[rows, cols, 0], u2 - cols, atol=(W - 1) / 65535 + 1e-9)
            np.testing.assert_allclose(of[rows, cols, 1], v2 - rows, atol=(H - 1) / 65535 + 1e-9)
        assert not (d / f"frames/forwardFlow/Camera_{c}/flow_{T - 1:05d}.png").exists()


def test_uint16_decoding_casts_before_scaling():
    bgr = np.full((2, 2, 3), 65535, np.uint16)
    np.testing.assert_allclose(decode_scene_flow(bgr), 10.0)
    flow, valid = decode_optical_flow(bgr)
    assert valid.all()
    np.testing.assert_allclose(flow, [[[1, 1]] * 2] * 2)


# ---------------------------------------------------------------------------------------------------
# Round trip against the synthetic truth
# ---------------------------------------------------------------------------------------------------


def _by_scene_camera(clips):
    out = {}
    for c in clips:
        out.setdefault((c.scene, c.meta(0)["camera"]), []).append(c)
    return out


def test_round_trip_cameras_depth_ids_masks(native, converted):
    _, scenes = native
    out, clips = converted
    groups = _by_scene_camera(clips)
    sx, sy = OUT_W / W, OUT_H / H
    n_frames = 0
    for sid, (sc, written) in scenes.items():
        for c, cam in enumerate(written.cameras):
            cl = groups[(sid.replace("/", "-"), f"Camera_{c}")]
            assert [cl_.meta(0)["frame_index"] for cl_ in cl] == list(range(0, T, 3))
            K_true = geometry.resize_K(cam.K_pix, sx, sy)
            for clip in cl:
                for i in range(len(clip)):
                    f = clip.frame(i, ["depth", "mask", "inst", "doppler"])
                    m = f["meta"]
                    t = m["frame_index"]
                    n_frames += 1
                    assert (m["width"], m["height"]) == (OUT_W, OUT_H) and m["timestamp"] is None
                    np.testing.assert_array_equal(np.array(m["K"]), K_true)
                    np.testing.assert_allclose(np.array(m["cam2world"]), cam.world_from_cam[t], atol=1e-4)
                    for k, P in m["instance_poses"].items():
                        np.testing.assert_allclose(np.array(P), sc.instance_poses[int(k)][t], atol=1e-4)
                    d_true = resize_nearest(cam.depth_z[t], (OUT_W, OUT_H))
                    ok = d_true > 0
                    np.testing.assert_array_equal(f["depth"] > 0, ok)
                    assert np.abs(f["depth"][ok] - d_true[ok]).max() <= 0.005 + 1e-5  # centimetre rounding
                    inst_true = resize_nearest(cam.inst[t], (OUT_W, OUT_H))
                    np.testing.assert_array_equal(f["inst"], np.where(ok, inst_true, 0))
                    np.testing.assert_array_equal((f["mask"] & MASK_VALID) > 0, ok)
                    np.testing.assert_array_equal((f["mask"] & MASK_SKY) > 0, ~ok)
                    dyn = np.isin(inst_true, sc.model.moving_ids(t)) & ok
                    np.testing.assert_array_equal((f["mask"] & MASK_DYNAMIC) > 0, dyn)
                    assert dyn.any()
    assert n_frames == len(scenes) * 2 * T
    idx = json.loads((out / "index.json").read_text())
    assert idx["coverage"]["scene_flow"]["kind"] == "dense" and idx["coverage"]["tracks"]["kind"] == "absent"


@pytest.mark.parametrize("max_side", ["0", "64"])
def test_validate_passes(native, tmp_path, max_side):
    """At native resolution and resized (the resized case needs the centre-consistent nearest resize:
    OpenCV's INTER_NEAREST gave 6.5% free-space violations on one pair at 64x24)."""
    root, _ = native
    out = tmp_path / "out"
    assert convert.run(_args(root, out, "--max-side", max_side, "--clip-length", "3")) == 0
    assert validate.main([str(out)]) == 0


def test_round_trip_scene_flow_and_doppler(native, converted):
    """clip.scene_flow(s, t) from the shards vs the analytic rigid motion of the stored surface points
    (<= 1e-3 m), and the stored Doppler vs v_r = p . v / |p| * fps computed here by hand."""
    _, scenes = native
    _, clips = converted
    groups = _by_scene_camera(clips)
    n_flow = n_dop = 0
    for sid, (sc, written) in scenes.items():
        for c, cam in enumerate(written.cameras):
            for clip in groups[(sid.replace("/", "-"), f"Camera_{c}")]:
                frames = [clip.frame(i, ["depth", "inst", "doppler"]) for i in range(len(clip))]
                for s, tgt in ((0, len(clip) - 1), (len(clip) - 1, 0)):
                    ms, mt = frames[s]["meta"], frames[tgt]["meta"]
                    K, wfc = np.array(ms["K"]), np.array(ms["cam2world"])
                    flow, valid = clip.scene_flow(s, tgt)
                    truth, tvalid = sc.model.scene_flow(
                        ms["frame_index"], mt["frame_index"], frames[s]["depth"], frames[s]["inst"], wfc, K
                    )
                    have = set(map(int, ms["instance_poses"])) & set(map(int, mt["instance_poses"])) | {0}
                    np.testing.assert_array_equal(valid, tvalid & np.isin(frames[s]["inst"], sorted(have)))
                    assert valid.mean() > 0.5
                    assert np.abs(flow[valid] - truth[valid]).max() <= 1e-3
                    assert np.all(flow[valid & (frames[s]["inst"] == 0)] == 0)
                    n_flow += int(valid.sum())
                for i, f in enumerate(frames):
                    t = f["meta"]["frame_index"]
                    if t + 1 >= T:
                        assert np.all(np.isnan(f["doppler"]))
                        continue
                    K = np.array(f["meta"]["K"])
                    A, B = cam.world_from_cam[t], cam.world_from_cam[t + 1]
                    flow_w, fvalid = sc.model.scene_flow(t, t + 1, f["depth"], f["inst"], A, K)
                    fvalid &= np.isin(f["inst"], [0, *sc.model.rigid_ids])
                    rows, cols = np.nonzero(~np.isnan(f["doppler"]))
                    known = set(zip(*np.nonzero(fvalid)))
                    assert set(zip(rows, cols)) <= known and len(rows) > 0.5 * len(known)
                    z = f["depth"][rows, cols].astype(np.float64)
                    p = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], 1)
                    Xw = p @ A[:3, :3].T + A[:3, 3]
                    p2 = (Xw + flow_w[rows, cols] - B[:3, 3]) @ B[:3, :3]
                    v_r = np.sum(p * (p2 - p), axis=1) / np.linalg.norm(p, axis=1) * FPS
                    np.testing.assert_allclose(f["doppler"][rows, cols], v_r, rtol=1e-4, atol=1e-4)
                    n_dop += len(rows)
    assert n_flow > 1000 and n_dop > 1000


def test_scene_stats_cross_check_the_dataset_flow_pngs(native, converted, tmp_path):
    out, _ = converted
    stats = json.loads((out / "scenes" / "Scene01-clone.json").read_text())["stats"]
    assert stats["camera1_in_camera0_m"] == pytest.approx([BASELINE_M, 0, 0], abs=1e-9)
    assert stats["world_vs_camera_pose_max_diff_m"] < 1e-6 and stats["is_moving_disagreements"] == 0
    for cam in ("Camera_0", "Camera_1"):
        chk = stats["flow_png_checks"][cam]
        assert chk["frames_checked"] == T - 1 and chk["sceneflow_png_matches_egocentric"]
        assert chk["sceneflow_ego_err_m"]["p99"] < 2e-3  # PNG step 0.3 mm plus centimetre depth rounding
        assert chk["sceneflow_world_motion_in_cam_t_err_m"]["median"] > 5 * chk["sceneflow_ego_err_m"]["median"]
        assert chk["optical_flow_err_px"]["p99"] < 0.05
    # a scene flow PNG of other semantics (here: all zero) is flagged, not silently accepted
    root = _copy(native, tmp_path)
    for p in (root / "Scene01/clone/frames/forwardSceneFlow/Camera_0").glob("*.png"):
        cv2.imwrite(str(p), np.full((H, W, 3), 32768, np.uint16))
    o2 = tmp_path / "out"
    assert convert.run(_args(root, o2, "--max-side", "32", "--scenes", "Scene01/clone")) == 0
    chk = json.loads((o2 / "scenes" / "Scene01-clone.json").read_text())["stats"]["flow_png_checks"]
    assert (
        not chk["Camera_0"]["sceneflow_png_matches_egocentric"] and chk["Camera_1"]["sceneflow_png_matches_egocentric"]
    )


def test_world_space_pose_source_and_split_archives_give_the_same_shards(native, converted, tmp_path):
    """--object-pose-source world reads the same motion; the download's parallel vkitti_2.0.3_* trees
    convert to byte-identical shards."""
    root, _ = native
    args = ("--max-side", str(OUT_W), "--clip-length", "3", "--scenes", "Scene02/clone")
    a, b = tmp_path / "a", tmp_path / "b"
    assert convert.run(_args(root, a, *args)) == 0
    assert convert.run(_args(root, b, *args, "--object-pose-source", "world")) == 0
    ca, cb = ([c for s in sorted((o / "shards").glob("*.tar")) for c in iter_clips(s)] for o in (a, b))
    assert len(ca) == len(cb) > 0
    compared = 0
    for x, y in zip(ca, cb):
        assert len(x) == len(y)
        for i in range(len(x)):
            assert x.meta(i)["instance_poses"].keys() == y.meta(i)["instance_poses"].keys()
            for k, P in x.meta(i)["instance_poses"].items():
                np.testing.assert_allclose(P, y.meta(i)["instance_poses"][k], atol=1e-9)
                compared += 1
    assert compared > 0
    split = tmp_path / "split_root"
    src = root / "Scene02/clone"
    for part in ("rgb", "depth", "instanceSegmentation", "forwardFlow", "forwardSceneFlow"):
        shutil.copytree(src / "frames" / part, split / f"vkitti_2.0.3_{part}/Scene02/clone/frames" / part)
    for txt in src.glob("*.txt"):
        (split / "vkitti_2.0.3_textgt/Scene02/clone").mkdir(parents=True, exist_ok=True)
        shutil.copy(txt, split / "vkitti_2.0.3_textgt/Scene02/clone" / txt.name)
    c = tmp_path / "c"
    assert convert.run(_args(split, c, "--max-side", str(OUT_W), "--clip-length", "3")) == 0
    assert list(shard_hashes(c).values()) == list(shard_hashes(a).values())


def test_options_splits_and_camera_selection(native):
    root, _ = native
    for bad in (
        {"cameras": "0,2"},
        {"cameras": "0,0"},
        {"object_pose_source": "box"},
        {"principal_point": "half"},
        {"fps": 0.0},
    ):
        with pytest.raises(ValueError):
            VKITTI2Options(**bad)
    with pytest.raises(ValueError, match="unknown vkitti2 split"):
        VKITTI2Converter(root, VKITTI2Options(split="train")).scenes()
    assert VKITTI2Converter(root, VKITTI2Options(split="clone")).scenes() == ["Scene01/clone", "Scene02/clone"]
    assert VKITTI2Converter(root, VKITTI2Options()).scenes() == sorted(SCENES)
    got = []
    VKITTI2Converter(root, VKITTI2Options(cameras="1", max_side=32)).convert_scene(
        "Scene01/fog", type("W", (), {"add_clip": lambda self, c: got.extend(f.extra["camera"] for f in c.frames)})()
    )
    assert set(got) == {"Camera_1"} and len(got) == T


# ---------------------------------------------------------------------------------------------------
# Failures, resume, kill-and-rerun
# ---------------------------------------------------------------------------------------------------


def _copy(native, tmp_path) -> Path:
    root, _ = native
    dst = tmp_path / "root"
    shutil.copytree(root, dst)
    return dst


BAD = "Scene01/fog"


def _edit_lines(rel, fn):
    def damage(root):
        p = root / BAD / rel
        p.write_text("\n".join(fn(p.read_text().splitlines())) + "\n")

    return damage


def _invert_extrinsics(lines):
    """Camera-to-world written where world-to-camera belongs."""
    out = [lines[0]]
    for ln in lines[1:]:
        r = ln.split()
        M = np.linalg.inv(np.array(r[2:], float).reshape(4, 4))
        M[3] = [0, 0, 0, 1]
        out.append(" ".join(r[:2] + [f"{v:.17g}" for v in M.reshape(-1)]))
    return out


# case: (damage(root), offending file relative to the scene, phrase of the reason)
FAILURES = {
    "missing_depth_frame": (
        lambda root: (root / BAD / "frames/depth/Camera_1/depth_00003.png").unlink(),
        "frames/depth/Camera_1/depth_00003.png",
        "missing depth",
    ),
    "missing_rgb_frame": (
        lambda root: (root / BAD / "frames/rgb/Camera_0/rgb_00002.jpg").unlink(),
        "frames/rgb/Camera_0/rgb_00002.jpg",
        "missing rgb",
    ),
    "corrupt_instance_png": (
        lambda root: (root / BAD / "frames/instanceSegmentation/Camera_0/instancegt_00001.png").write_bytes(
            b"\x89PNG junk"
        ),
        "frames/instanceSegmentation/Camera_0/instancegt_00001.png",
        "unreadable",
    ),
    "truncated_depth_png": (
        lambda root: (lambda p: p.write_bytes(p.read_bytes()[:-40]))(
            root / BAD / "frames/depth/Camera_0/depth_00004.png"
        ),
        "frames/depth/Camera_0/depth_00004.png",
        "truncated",
    ),
    "truncated_rgb_jpg": (
        lambda root: (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]))(
            root / BAD / "frames/rgb/Camera_1/rgb_00000.jpg"
        ),
        "frames/rgb/Camera_1/rgb_00000.jpg",
        "truncated",
    ),
    "rgb_instance_png": (
        lambda root: (lambda p: Image.open(p).convert("RGB").save(p))(
            root / BAD / "frames/instanceSegmentation/Camera_1/instancegt_00002.png"
        ),
        "frames/instanceSegmentation/Camera_1/instancegt_00002.png",
        "palette",
    ),
    "mismatched_intrinsic_count": (
        _edit_lines("intrinsic.txt", lambda ls: ls[:-1]),
        "intrinsic.txt",
        "mismatched counts",
    ),
    "missing_extrinsic_frame": (
        _edit_lines("extrinsic.txt", lambda ls: [ls[0]] + [ln for ln in ls[1:] if not ln.startswith("2 ")]),
        "extrinsic.txt",
        "missing frame(s) [2]",
    ),
    "unknown_pose_header": (
        _edit_lines(
            "pose.txt", lambda ls: [ls[0].replace("rotation_world_space_y", "rotation_world_space_yaw")] + ls[1:]
        ),
        "pose.txt",
        "unknown column header",
    ),
    "short_pose_row": (
        _edit_lines("pose.txt", lambda ls: ls[:2] + [" ".join(ls[2].split()[:-1])] + ls[3:]),
        "pose.txt",
        "fields",
    ),
    "inverted_extrinsics": (_edit_lines("extrinsic.txt", _invert_extrinsics), "extrinsic.txt", "Camera_1 sits"),
    "cameras_disagree_on_a_box": (
        _edit_lines(
            "pose.txt",
            lambda ls: (
                [ls[0]]
                + [
                    " ".join(r[:13] + [str(float(r[13]) + 0.5)] + r[14:]) if r[1] == "1" else ln
                    for ln, r in ((ln, ln.split()) for ln in ls[1:])
                ]
            ),
        ),
        "pose.txt",
        "from Camera_0's",
    ),
}


@pytest.mark.parametrize("case", sorted(FAILURES))
def test_failure_names_the_file_and_the_other_scenes_finish(native, tmp_path, case):
    root = _copy(native, tmp_path)
    damage, bad_rel, reason = FAILURES[case]
    damage(root)
    out = tmp_path / "out"
    assert convert.run(_args(root, out, "--max-side", "32")) == 1
    rep = json.loads((out / "report.json").read_text())
    assert sorted(c["scene"] for c in rep["converted"]) == sorted(set(SCENES) - {BAD})
    (failed,) = rep["failed"]
    assert failed["scene"] == BAD
    assert failed["file"] is not None and Path(failed["file"]) == root / BAD / bad_rel, failed
    assert reason in failed["error"], failed["error"]


def test_resume_redoes_only_the_failed_scene(native, tmp_path):
    root = _copy(native, tmp_path)
    p = root / BAD / "frames/depth/Camera_0/depth_00001.png"
    good = p.read_bytes()
    p.write_bytes(b"garbage")
    out = tmp_path / "out"
    args = _args(root, out, "--max-side", "32")
    assert convert.run(args) == 1
    first = shard_hashes(out)
    p.write_bytes(good)
    assert convert.run(args + ["--resume"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert [c["scene"] for c in rep["converted"]] == [BAD]
    assert sorted(s["scene"] for s in rep["skipped"]) == sorted(set(SCENES) - {BAD})
    second = shard_hashes(out)
    assert {k: v for k, v in second.items() if k in first} == first and len(second) == len(SCENES)


def test_kill_and_rerun_gives_identical_shards(native, tmp_path):
    root, _ = native
    args = ["--root", str(root), "--max-side", "0", "--clip-length", "2", "--rgb-lossless"]
    clean, killed = tmp_path / "clean", tmp_path / "killed"
    run_cli(convert_cmd("vkitti2", clean, *args))
    kill_after_first_scene_then_resume(convert_cmd("vkitti2", killed, *args), killed)
    assert shard_hashes(killed) == shard_hashes(clean)
