"""ScanNet++ DSLR: static synthetic scene -> native layout (fisheye JPEGs, anonymisation masks,
transforms.json, COLMAP text model, mesh) -> converter (through the real driver) -> shards, against the
synthetic ground truth: poses in the mesh frame, the undistorted K, mesh-rendered depth, undistorted
images, masks, static-zero flow; failures reported per scene; kill-and-resume gives the same shards."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from convert_testlib import (
    convert_cmd,
    iter_frames,
    kill_after_first_scene_then_resume,
    read_clips,
    run_cli,
    run_convert,
    shard_hashes,
    truncate,
)

import manifests
from datagen import geometry, validate
from datagen.converters.scannetpp import MeshDepthRenderer, ScanNetppOptions, transforms_to_world_from_cam
from datagen.format import MASK_IMAGE_INVALID, MASK_VALID
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.scannetpp import (
    DEFAULT_MESH_FROM_WORLD,
    NS_WORLD_PERMUTATION,
    fisheye_K,
    transform_matrix_from_c2w,
    write_scannetpp,
)

W, H = 120, 80  # native fisheye size (the release's 1752 x 1168 is 3:2 as well)
T = 6
L = 3  # views per clip: two clips per scene
SMALL = 64  # --max-side of the resized run


@pytest.fixture(scope="module")
def scene():
    return generate_scene(SceneConfig(seed=3, width=16, height=12, num_frames=T, num_rigid=0, num_nonrigid=0), "a")


@pytest.fixture(scope="module")
def conv(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("snpp")
    d = write_scannetpp(scene, base / "root", "0a1b2c3d4e", W, H)
    assert run_convert("scannetpp", base / "root", base / "out", "--max-side", "0", clip_length=L) == 0
    assert run_convert("scannetpp", base / "root", base / "small", "--max-side", str(SMALL), clip_length=L) == 0
    return {
        "root": base / "root",
        "dir": d,
        "out": base / "out",
        "clips": read_clips(base / "out"),
        "small": read_clips(base / "small"),
    }


def _true_K(w, h):
    """The undistorted K of the TRUE fisheye camera, resized to (w, h) (computed from the fixture's
    OpenCV-centred K, not from anything the converter read)."""
    K, D = fisheye_K(W, H)
    Kn = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, D, (W, H), np.eye(3), balance=0.0)
    return geometry.resize_K(Kn, w / W, h / H)


def _truth(scene, t, w, h):
    return scene.model.render(float(scene.timestamps[t]), scene.world_from_cam[t], _true_K(w, h), w, h)


# ----------------------------------------------------------------------------------------------------
# conventions
# ----------------------------------------------------------------------------------------------------

# A ScanNet++ frame (scene 56a0ec536c, DSC03534) as quoted in the nerfstudio PR #2498 thread: the COLMAP
# camera-to-world (inverted images.txt pose) and the same frame's transforms.json matrix.
_COLMAP_C2W = np.array(
    [
        [-0.74302961, 0.32258907, -0.58638137, 3.327299],
        [0.66483297, 0.45637146, -0.59137312, 2.70114165],
        [0.07683719, -0.82925348, -0.55356532, 1.35660008],
        [0, 0, 0, 1.0],
    ]
)
_NS_MATRIX = np.array(
    [
        [0.66483301, -0.45637144, 0.591373122, 2.70114157],
        [-0.74302967, -0.322589057, 0.586381441, 3.32729927],
        [-0.07683724, -0.829253521, -0.55356538, -1.35660021],
        [0, 0, 0, 1.0],
    ]
)


def test_transforms_convention_matches_release_numbers():
    np.testing.assert_allclose(transforms_to_world_from_cam(_NS_MATRIX), _COLMAP_C2W, atol=2e-7)
    np.testing.assert_allclose(transform_matrix_from_c2w(_COLMAP_C2W), _NS_MATRIX, atol=2e-7)
    # P acts on the world (left), the OpenGL flip on the camera (right); the other placements are wrong
    P, F = NS_WORLD_PERMUTATION, np.diag([1.0, -1.0, -1.0, 1.0])
    assert np.abs(_NS_MATRIX @ F @ P - _COLMAP_C2W).max() > 0.5
    assert np.abs(P @ _NS_MATRIX - _COLMAP_C2W).max() > 0.5
    np.testing.assert_array_equal(P @ P, np.eye(4))
    assert np.linalg.det(P[:3, :3]) == 1  # a proper rotation: 180 degrees about (1, 1, 0) / sqrt(2)
    geometry.check_rigid(transforms_to_world_from_cam(_NS_MATRIX), atol=1e-6)


def test_native_layout(conv, scene):
    d = conv["dir"]
    tr = json.loads((d / "dslr/nerfstudio/transforms.json").read_text())
    assert tr["camera_model"] == "OPENCV_FISHEYE" and (tr["w"], tr["h"]) == (W, H)
    assert {"fl_x", "fl_y", "cx", "cy", "k1", "k2", "k3", "k4"} <= set(tr)
    assert len(tr["frames"]) == T - 2 and len(tr["test_frames"]) == 2
    names = [f["file_path"] for f in tr["frames"] + tr["test_frames"]]
    assert names[0] == "DSC00101.JPG" and all((d / "dslr/resized_images" / n).is_file() for n in names)
    assert all((d / "dslr/resized_anon_masks" / f["mask_path"]).is_file() for f in tr["frames"])
    cam = [ln for ln in (d / "dslr/colmap/cameras.txt").read_text().splitlines() if not ln.startswith("#")]
    assert cam[0].split()[:4] == ["1", "OPENCV_FISHEYE", str(W), str(H)]
    K, _ = fisheye_K(W, H)
    assert float(cam[0].split()[6]) == pytest.approx(K[0, 2] + 0.5)  # COLMAP pixel centres
    mask = cv2.imread(str(d / "dslr/resized_anon_masks/DSC00101.png"), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8 and set(np.unique(mask)) == {0, 255}
    # the mesh frame differs from the synthetic world; transform_matrix is P c2w_mesh diag(1,-1,-1,1)
    c2w_mesh = DEFAULT_MESH_FROM_WORLD @ scene.world_from_cam[0]
    np.testing.assert_allclose(
        np.asarray(tr["frames"][0]["transform_matrix"]), transform_matrix_from_c2w(c2w_mesh), atol=1e-12
    )
    assert np.abs(DEFAULT_MESH_FROM_WORLD - np.eye(4)).max() > 0.5


def test_mesh_renderer_is_exact_and_double_sided():
    """A plane z = 2 (OpenCV camera at the origin) wound so that it faces AWAY from the camera: the
    culling segmentation pass would drop it; the converter's renderer must see it at exactly 2 m."""
    V = np.array([[-9, -9, 2.0], [9, -9, 2.0], [9, 9, 2.0], [-9, 9, 2.0]])
    for faces in (np.array([[0, 1, 2], [0, 2, 3]]), np.array([[0, 2, 1], [0, 3, 2]])):
        depth = MeshDepthRenderer(V, faces, 0.05, 20.0).render(np.eye(4), geometry.make_K(40, 40, 31.5, 23.5), 64, 48)
        np.testing.assert_allclose(depth, 2.0, rtol=1e-5)
    # tilted plane: z = 2 + 0.5 x, analytic planar depth per pixel (pins the +0.5 intrinsics shift)
    K = geometry.make_K(40, 41, 30.2, 22.7)
    V = np.array([[-4, -4, 0.0], [4, -4, 0.0], [4, 4, 0.0], [-4, 4, 0.0]])
    V[:, 2] = 2 + 0.5 * V[:, 0]
    depth = MeshDepthRenderer(V, np.array([[0, 1, 2], [0, 2, 3]]), 0.05, 20.0).render(np.eye(4), K, 64, 48)
    u = np.arange(64)[None, :]
    x_over_z = (u - K[0, 2]) / K[0, 0]
    want = np.broadcast_to(2 / (1 - 0.5 * x_over_z), depth.shape)
    assert np.median(np.abs(depth - want) / want) < 1e-4


# ----------------------------------------------------------------------------------------------------
# geometry against the synthetic truth
# ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["clips", "small"])
def test_poses_in_mesh_frame_match_truth(scene, conv, which):
    frames = list(iter_frames(conv[which]))
    assert len(frames) == T
    for t, (c, i) in enumerate(frames):
        want = DEFAULT_MESH_FROM_WORLD @ scene.world_from_cam[t]
        assert np.abs(c.meta(i)["cam2world"] - want).max() <= 1e-4


@pytest.mark.parametrize("which", ["clips", "small"])
def test_intrinsics_exact_after_resize(conv, which):
    for c, i in iter_frames(conv[which]):
        m = c.meta(i)
        assert (m["width"], m["height"]) == ((W, H) if which == "clips" else (SMALL, round(H * SMALL / W)))
        np.testing.assert_allclose(m["K"], _true_K(m["width"], m["height"]), rtol=0, atol=1e-9)


def _interior(depth: np.ndarray) -> np.ndarray:
    """Pixels away from depth edges: inverse depth is affine in the pixel coordinates on a plane, so
    its second differences vanish inside a planar patch; pixels where they do not (or next to no
    surface) are edges, dilated by one pixel."""
    ok = depth > 0
    inv = np.where(ok, 1.0 / np.where(ok, depth, 1.0), 0.0)
    edge = ~ok
    for axis in (0, 1):
        d2 = np.abs(np.roll(inv, 1, axis) + np.roll(inv, -1, axis) - 2 * inv)
        edge |= d2 > 1e-3 * inv
    edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = True
    return ok & ~cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)


@pytest.mark.parametrize("which", ["clips", "small"])
def test_rendered_depth_matches_truth(scene, conv, which):
    for t, (c, i) in enumerate(iter_frames(conv[which])):
        m, f = c.meta(i), c.frame(i, ["depth", "mask"])
        truth = _truth(scene, t, m["width"], m["height"]).depth_z
        image_ok = (f["mask"] & MASK_IMAGE_INVALID) == 0
        sel = _interior(truth) & image_ok
        assert sel.mean() > 0.25  # sky, anonymised blobs and edge bands excluded
        assert np.all(f["depth"][sel] > 0)
        rel = np.abs(f["depth"][sel] - truth[sel]) / truth[sel]
        assert np.median(rel) <= 1e-3, np.median(rel)
        assert np.all(f["depth"][truth == 0] == 0)  # no surface in the truth (sky): none in the mesh render


def test_undistorted_images_match_a_direct_pinhole_render(scene, conv):
    """PSNR of the converted (undistorted) image vs the scene rendered directly at the undistorted K.

    Threshold 29 dB: the fixture's fisheye JPEG is a bilinear resample of a 3x supersampled render
    (JPEG q95), and the converter resamples it bilinearly again, which gives ~31.8 dB here; the same
    comparison against a render whose principal point is off by 1 px gives ~26.6 dB, and the unshifted
    COLMAP convention (a 0.5 px error) ~30.1 dB, both checked below to be worse."""
    psnr = []
    for t, (c, i) in enumerate(iter_frames(conv["clips"])):
        f = c.frame(i, ["rgb", "mask"])
        ok = (f["mask"] & MASK_IMAGE_INVALID) == 0
        truth = _truth(scene, t, W, H).rgb
        K1 = _true_K(W, H)
        K1[0, 2] += 1.0
        off = scene.model.render(float(scene.timestamps[t]), scene.world_from_cam[t], K1, W, H).rgb

        def p(a, b):
            return 10 * np.log10(255.0**2 / ((a.astype(float) - b.astype(float)) ** 2)[ok].mean())

        psnr.append(p(f["rgb"], truth))
        assert p(f["rgb"], truth) > p(f["rgb"], off) + 3.0
    print(f"undistorted vs direct pinhole render: PSNR {np.round(psnr, 2).tolist()} dB")
    assert min(psnr) >= 29.0


def test_masks_honoured(conv):
    """Bit 8 exactly where the fisheye anonymisation mask (looked up independently through the fisheye
    model) is 0, up to a one-pixel band at blob borders; depth 0 and no valid bit there."""
    K, D = fisheye_K(W, H)
    tr = json.loads((conv["dir"] / "dslr/nerfstudio/transforms.json").read_text())
    entries = sorted(tr["frames"] + tr["test_frames"], key=lambda e: e["file_path"])
    for (c, i), e in zip(iter_frames(conv["clips"]), entries):
        m, f = c.meta(i), c.frame(i, ["depth", "mask"])
        assert m["image_name"] == e["file_path"]
        fish = cv2.imread(str(conv["dir"] / "dslr/resized_anon_masks" / e["mask_path"]), cv2.IMREAD_UNCHANGED)
        rays = geometry.ray_directions(np.asarray(m["K"]), H, W, normalize=False)
        xy = (rays[..., :2] / rays[..., 2:3]).reshape(-1, 1, 2)
        uv = cv2.fisheye.distortPoints(xy, K, D).reshape(H, W, 2)
        near = fish[
            np.clip(np.rint(uv[..., 1]).astype(int), 0, H - 1), np.clip(np.rint(uv[..., 0]).astype(int), 0, W - 1)
        ]
        anon_core = cv2.erode((fish == 0).astype(np.uint8), np.ones((3, 3), np.uint8))
        clear_core = cv2.erode((fish == 255).astype(np.uint8), np.ones((5, 5), np.uint8))
        core = (
            anon_core[
                np.clip(np.rint(uv[..., 1]).astype(int), 0, H - 1), np.clip(np.rint(uv[..., 0]).astype(int), 0, W - 1)
            ]
            > 0
        )
        clear = (
            clear_core[
                np.clip(np.rint(uv[..., 1]).astype(int), 0, H - 1), np.clip(np.rint(uv[..., 0]).astype(int), 0, W - 1)
            ]
            > 0
        )
        inside = (uv[..., 0] > 1) & (uv[..., 0] < W - 2) & (uv[..., 1] > 1) & (uv[..., 1] < H - 2)
        invalid = (f["mask"] & MASK_IMAGE_INVALID) > 0
        assert core.sum() > 20 and np.all(invalid[core]), "anonymised pixels not flagged"
        assert not np.any(invalid[clear & inside]), "clear pixels flagged"
        assert abs(invalid.mean() - (near == 0).mean()) < 0.02
        assert np.all(f["depth"][invalid] == 0) and not np.any(f["mask"][invalid] & MASK_VALID)
        np.testing.assert_array_equal((f["mask"] & MASK_VALID) > 0, f["depth"] > 0)


def test_scene_flow_is_static_zero(scene, conv):
    c = conv["clips"][0]
    for s, t in ((0, 2), (2, 1)):
        flow, valid = c.scene_flow(s, t)
        f = c.frame(s, ["depth", "mask"])
        np.testing.assert_array_equal(valid, (f["mask"] & MASK_VALID) > 0)
        assert valid.mean() > 0.4 and np.all(flow == 0)


def test_clips_are_covisible_multiview_sets(conv):
    clips = conv["clips"]
    assert [len(c) for c in clips] == [L, L] and all(c.meta(0)["clip_kind"] == "multiview" for c in clips)
    names = [c.meta(i)["image_name"] for c, i in iter_frames(clips)]
    assert names == sorted(names) and [c.meta(i)["nvs_split"] for c, i in iter_frames(clips)][-2:] == ["test", "test"]
    for c in clips:
        for i in range(len(c)):
            cov = c.meta(i)["covisibility"]
            assert sorted(cov) == sorted(j for j in range(len(c)) if j != i)
            assert all(0.3 < s <= 1 for s in cov.values()), cov
    m = clips[0].meta(0)
    assert m["timestamp"] is None and m["source_files"][0] == "data/0a1b2c3d4e/dslr/resized_images/DSC00101.JPG"
    assert "data/0a1b2c3d4e/scans/mesh_aligned_0.05.ply" in m["source_files"] and m["depth_units"] == "m"


def test_output_validates_and_declares_coverage(conv):
    assert validate.main([str(conv["out"])]) == 0
    idx = read_index(conv["out"])
    assert sorted(idx["fields"]) == sorted(["frame.json", "rgb.jpg", "depth.exr", "mask.png"])
    cov = idx["coverage"]
    assert cov["scene_flow"] == {"kind": "static_zero", "metric": True}
    assert cov["depth"]["kind"] == "dense" and cov["pose"]["metric"] is True
    assert cov["doppler"]["kind"] == "absent" and cov["tracks"]["kind"] == "absent"


# ----------------------------------------------------------------------------------------------------
# options, splits, frame selection
# ----------------------------------------------------------------------------------------------------


def test_options_are_validated():
    with pytest.raises(ValueError, match="intrinsics_pixel_center"):
        ScanNetppOptions(intrinsics_pixel_center="raster")
    with pytest.raises(ValueError, match="znear"):
        ScanNetppOptions(znear=0)
    with pytest.raises(ValueError, match="pose_tolerance"):
        ScanNetppOptions(pose_tolerance_m=0)
    with pytest.raises(ValueError, match="unknown"):
        ScanNetppOptions.from_dict({"pose_tolerence_m": 1})


def test_split_option_and_manifest(scene, tmp_path):
    root = tmp_path / "root"
    write_scannetpp(scene, root, "aaaa000001", 48, 32)
    write_scannetpp(scene, root, "bbbb000002", 48, 32)
    (root / "splits").mkdir()
    (root / "splits" / "nvs_sem_val.txt").write_text("bbbb000002\n")
    (root / "splits" / "nvs_sem_train.txt").write_text("aaaa000001\ncccc000003\n")
    assert run_convert("scannetpp", root, tmp_path / "val", "--split", "nvs_sem_val", clip_length=L) == 0
    assert [r["scene"] for r in json.loads((tmp_path / "val" / "report.json").read_text())["converted"]] == [
        "bbbb000002"
    ]
    for bad in ("nvs_sem_train", "sem_test", "nonexistent"):  # missing scene / missing split file / unknown split
        with pytest.raises(SystemExit):
            run_convert("scannetpp", root, tmp_path / "x", "--split", bad, clip_length=L)
    man = manifests.load_manifest("scannetpp")
    assert {"nvs_sem_train", "nvs_sem_val"} <= set(man["splits"]) and man["splits"]["nvs_sem_val"]["verified"] is True
    assert "non-commercial" in man["source"]["licence"]


def test_hidden_test_frames_and_bad_frames_are_skipped(scene, tmp_path):
    root = tmp_path / "root"
    d = write_scannetpp(scene, root, "hidden0001", 48, 32)
    tr_path = d / "dslr/nerfstudio/transforms.json"
    tr = json.loads(tr_path.read_text())
    for f in tr["test_frames"]:
        (d / "dslr/resized_images" / f["file_path"]).unlink()  # the hidden NVS test scenes withhold them
    tr["frames"][1]["is_bad"] = True
    tr_path.write_text(json.dumps(tr))
    assert run_convert("scannetpp", root, tmp_path / "o", clip_length=L) == 0
    rec = json.loads((tmp_path / "o" / "scenes" / "hidden0001.json").read_text())
    assert rec["stats"]["frames"] == T - 3 and rec["stats"]["test_frames"] == 0
    names = [c.meta(i)["image_name"] for c, i in iter_frames(read_clips(tmp_path / "o"))]
    assert tr["frames"][1]["file_path"] not in names


# ----------------------------------------------------------------------------------------------------
# failures: each broken scene fails alone, named with its file and reason; the others convert
# ----------------------------------------------------------------------------------------------------


def _edit_json(p: Path, fn):
    t = json.loads(p.read_text())
    fn(t)
    p.write_text(json.dumps(t))


def _no_permutation(t):
    """transform_matrix written as a plain OpenGL c2w of the mesh frame (the permutation forgotten)."""
    for f in t["frames"] + t["test_frames"]:
        f["transform_matrix"] = (NS_WORLD_PERMUTATION @ np.asarray(f["transform_matrix"])).tolist()


def _unregistered(d: Path):
    p = d / "dslr/colmap/images.txt"
    p.write_text(p.read_text().replace("DSC00105.JPG", "DSC99999.JPG"))


TR = "dslr/nerfstudio/transforms.json"
FAILURES = {
    # scene: (break it, expected file suffix, expected words in the reason)
    "missing_mesh": (
        lambda d: (d / "scans/mesh_aligned_0.05.ply").unlink(),
        "scans/mesh_aligned_0.05.ply",
        "missing mesh",
    ),
    "unknown_camera_model": (
        lambda d: _edit_json(d / TR, lambda t: t.update(camera_model="OPENCV")),
        TR,
        "unknown camera_model 'OPENCV'",
    ),
    "poses_disagree": (
        lambda d: _edit_json(d / TR, _no_permutation),
        TR,
        "transforms.json and colmap/images.txt disagree",
    ),
    "missing_image": (
        lambda d: (d / "dslr/resized_images/DSC00103.JPG").unlink(),
        "dslr/resized_images/DSC00103.JPG",
        "missing image",
    ),
    "truncated_image": (
        lambda d: truncate(d / "dslr/resized_images/DSC00105.JPG"),
        "dslr/resized_images/DSC00105.JPG",
        "truncated",
    ),
    "missing_mask": (
        lambda d: (d / "dslr/resized_anon_masks/DSC00101.png").unlink(),
        "dslr/resized_anon_masks/DSC00101.png",
        "missing anonymisation mask",
    ),
    "intrinsics_disagree": (
        lambda d: _edit_json(d / TR, lambda t: t.update(fl_x=t["fl_x"] * 1.01)),
        "dslr/colmap/cameras.txt",
        "differs from transforms.json",
    ),
    "unregistered_image": (_unregistered, "dslr/colmap/images.txt", "not registered"),
    "missing_test_image": (
        lambda d: (d / "dslr/resized_images/DSC00111.JPG").unlink(),
        "dslr/resized_images/DSC00111.JPG",
        "missing image of a test frame",
    ),
    "missing_transforms": (lambda d: (d / TR).unlink(), TR, "missing transforms.json"),
}


@pytest.fixture(scope="module")
def failures(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("failures")
    root = base / "root"
    write_scannetpp(scene, root, "good", 96, 64)  # large enough for validate's nearest-pixel reprojection
    for name, (breaker, _, _) in FAILURES.items():
        breaker(write_scannetpp(scene, root, name, 48, 32))
    rc = run_convert("scannetpp", root, base / "out", clip_length=L)
    return rc, json.loads((base / "out" / "report.json").read_text()), base


def test_failures_are_isolated_and_exit_nonzero(failures):
    rc, report, base = failures
    assert rc == 1
    assert [c["scene"] for c in report["converted"]] == ["good"]
    assert sorted(f["scene"] for f in report["failed"]) == sorted(FAILURES)
    assert [p.name for p in (base / "out" / "shards").iterdir()] == ["scannetpp-good-00000.tar"]
    assert validate.main([str(base / "out")]) == 0


@pytest.mark.parametrize("case", sorted(FAILURES))
def test_failure_names_file_and_reason(failures, case):
    _, report, _ = failures
    rec = {f["scene"]: f for f in report["failed"]}[case]
    _, suffix, words = FAILURES[case]
    assert rec["file"] is not None and rec["file"].endswith(f"data/{case}/{suffix}"), rec
    assert words in rec["error"], rec


def test_pose_tolerance_is_effective(scene, tmp_path):
    """A 2 mm disagreement between the two pose files fails at the default 1 mm and converts at 5 mm."""
    root = tmp_path / "root"
    d = write_scannetpp(scene, root, "nudged0001", 48, 32)

    def nudge(t):
        t["frames"][0]["transform_matrix"][0][3] += 0.002

    _edit_json(d / TR, nudge)
    assert run_convert("scannetpp", root, tmp_path / "strict", clip_length=L) == 1
    assert run_convert("scannetpp", root, tmp_path / "loose", "--pose-tolerance-m", "0.005", clip_length=L) == 0


# ----------------------------------------------------------------------------------------------------
# resume: a killed run, rerun with --resume, gives the shards of one clean run
# ----------------------------------------------------------------------------------------------------


def test_kill_then_resume_gives_the_same_shards(scene, tmp_path):
    root = tmp_path / "root"
    for k in range(4):
        write_scannetpp(scene, root, f"scene{k:05d}", 64, 42)
    args = ["--root", str(root), "--clip-length", str(L)]
    clean, killed = tmp_path / "clean", tmp_path / "killed"
    run_cli(convert_cmd("scannetpp", clean, *args))
    assert len(shard_hashes(clean)) == 4
    kill_after_first_scene_then_resume(convert_cmd("scannetpp", killed, *args), killed)
    assert shard_hashes(killed) == shard_hashes(clean)
