"""``python -m datagen.audit``: defects injected into a native fixture are flagged at exactly their frames
(give or take a neighbour); clean fixtures of several converters raise no flag; the output contract
(audit.json, audit.md with a plot per flagged scene); the per-frame checks against analytic values.

The ground truth is the synthetic scene: the defects are made to its arrays before the PointOdyssey
writer encodes them (a camera moved 3 cm and turned 1 degree, a depth map scaled by 1.05, the tracks
shifted by 5 cm, each at one frame), so the flagged frames are known without the audit's help.
"""

import dataclasses
import json

import numpy as np
import pytest
from convert_testlib import run_convert
from s3_testlib import object_bytes, upload_tree

from datagen import geometry
from datagen.audit import checks, thresholds
from datagen.audit.__main__ import main as audit_main
from datagen.audit.driver import audit_dataset
from datagen.audit.thresholds import RULES, Rule, robust_threshold
from datagen.format import MASK_DYNAMIC, MASK_VALID
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.catalog import DATASETS, write_clean_fixture
from datagen.synthetic.native.pointodyssey import write_pointodyssey

T, W, H, L = 16, 64, 48, 8  # two clips of 8 frames
POSE, DEPTH, TRACKS = 2, 5, 11  # defect frames, >= 3 apart (pair residuals reach 2 frames)
#: The false-alarm test covers every converter's clean fixture (the catalog's DATASETS: every registered
#: converter but ``synthetic``, kept complete by test_every_converter_has_a_clean_fixture). OWN_SCENE: written
#: from the catalog's own scene (64x48, 6 frames): the static multi-view ones need a static scene, and
#: DynamicReplica, VKITTI2 and Parallel Domain render more cameras. CLEAN: from the shared scene below.
#: PointOdyssey's is the clean copy beside the defective scene. bench/audit.py --clean covers all at 160x120.
OWN_SCENE = ("blendedmvs", "megadepth", "scannetpp", "dynamicreplica", "vkitti2", "paralleldomain4d")
CLEAN = tuple(d for d in DATASETS if d not in OWN_SCENE and d != "pointodyssey")


@pytest.fixture(scope="module")
def scene():
    # rigid objects only, so that the Kubric writer takes the scene too
    return generate_scene(SceneConfig(seed=3, width=W, height=H, num_frames=T, fps=30.0, num_nonrigid=0), "po_a")


def moved(world_from_cam, metres=0.03, degrees=1.0):
    """world_from_cam @ M: the camera turned ``degrees`` about an oblique axis and moved ``metres`` along
    an oblique direction, both in its own frame."""
    axis = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    a = np.radians(degrees)
    Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    M = np.eye(4)
    M[:3, :3] = np.eye(3) + np.sin(a) * Kx + (1 - np.cos(a)) * Kx @ Kx
    M[:3, 3] = metres * np.array([0.6, -0.48, 0.64])
    return world_from_cam @ M


@pytest.fixture(scope="module")
def defective(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("audit_po")
    tracks = dataclasses.replace(scene.tracks, xyz=scene.tracks.xyz.copy())
    bad = dataclasses.replace(
        scene, world_from_cam=scene.world_from_cam.copy(), depth_z=scene.depth_z.copy(), tracks=tracks
    )
    bad.world_from_cam[POSE] = moved(bad.world_from_cam[POSE])
    bad.depth_z[DEPTH] = (bad.depth_z[DEPTH] * 1.05).astype(np.float32)
    bad.tracks.xyz[TRACKS] += 0.05 * np.array([0.0, 0.6, 0.8])
    write_pointodyssey(bad, base / "root", "train")
    write_pointodyssey(scene, base / "root", "train", name="po_clean")  # the same scene without defects
    assert run_convert("pointodyssey", base / "root", base / "out", "--max-side", "0", clip_length=L) == 0
    return base / "out"


def test_injected_defects_are_flagged_at_their_frames(defective, tmp_path):
    assert (
        audit_main([str(defective), "--out", str(tmp_path / "audit.json"), "--report", str(tmp_path / "audit.md")]) == 0
    )
    doc = json.loads((tmp_path / "audit.json").read_text())
    by_frame = {}
    for f in doc["flags"]:
        by_frame.setdefault(f["frame_index"], set()).add(f["check"])
        assert set(f) == {"scene", "key", "frame_index", "check", "value", "threshold"}
        assert f["value"] > f["threshold"] and f["key"].startswith("pointodyssey/train-po_a/")
    # each defect flagged at its frame or a neighbour, by the checks that see it; nothing else flagged
    for t, expected in (
        (POSE, {"pose_jump_r", "pose_jump_t"}),
        (DEPTH, {"depth_scale", "track_depth"}),
        (TRACKS, {"track_projection"}),
    ):
        near = set().union(*(by_frame.get(j, set()) for j in (t - 1, t, t + 1)))
        assert expected <= near, (t, by_frame)
    assert set(by_frame) <= {j for t in (POSE, DEPTH, TRACKS) for j in (t - 1, t, t + 1)}, by_frame
    assert by_frame.keys() & {POSE, DEPTH, TRACKS} == {
        POSE,
        DEPTH,
        TRACKS,
    }  # the wrong frame itself, not only a neighbour
    assert doc["dataset"] == "pointodyssey" and doc["scenes"] == 2 and doc["frames_checked"] == 2 * T
    assert {f["scene"] for f in doc["flags"]} == {"train-po_a"}  # the clean copy raises none
    # the converter derives dynamic masks from track motion: shifting every track at frame 11 marks all of
    # clip 1 of po_a dynamic, which leaves it no static pixel to reproject (8 frames of po_a, 16 of po_clean)
    assert doc["per_check"]["depth_scale"]["flagged"] >= 1 and doc["per_check"]["reprojection"]["frames"] == 8 + T
    # the flagged frame's key is frame.json's frame_index: clip 1 holds frames 8..15
    assert any(f["key"].endswith("c00001_f00003") and f["frame_index"] == TRACKS for f in doc["flags"])
    md = (tmp_path / "audit.md").read_text()
    assert "## Flagged scenes" in md and "audit_train-po_a.png" in md
    assert (tmp_path / "audit_train-po_a.png").stat().st_size > 1000


def test_a_wrong_instance_pose_is_flagged_at_its_frame(scene, tmp_path, monkeypatch):
    """Kubric's metadata gives every object's pose per frame; the renders are the scene's own. The pose
    of every object written for frame 5 is moved 5 cm and turned 3 degrees: the rigid scene flow of
    frames 4 -> 5 and 5 -> 6 then carries the objects' pixels off the depth they land on."""
    bad_frame, true_pose = 5, scene.model.instance_pose
    monkeypatch.setattr(
        scene.model,
        "instance_pose",
        lambda k, t: moved(true_pose(k, t), 0.05, 3.0) if t == bad_frame else true_pose(k, t),
    )
    extra = write_clean_fixture("kubric", tmp_path / "root", scene=scene)
    monkeypatch.undo()
    assert run_convert("kubric", tmp_path / "root", tmp_path / "out", *extra, clip_length=L) == 0
    doc, _ = audit_dataset(tmp_path / "out")
    assert {(f["frame_index"], f["check"]) for f in doc["flags"]} == {(bad_frame, "flow_depth")}


@pytest.mark.parametrize("dataset", CLEAN)
def test_clean_fixtures_raise_no_flag(dataset, scene, tmp_path):
    extra = write_clean_fixture(dataset, tmp_path / "root", scene=scene)
    assert run_convert(dataset, tmp_path / "root", tmp_path / "out", *extra, clip_length=L) == 0
    doc, _ = audit_dataset(tmp_path / "out")
    assert doc["frames_checked"] > 0
    assert doc["flags"] == [], [(f["frame_index"], f["check"], f["value"], f["threshold"]) for f in doc["flags"]]


@pytest.mark.parametrize("dataset", OWN_SCENE)
def test_clean_fixtures_of_their_own_scene_raise_no_flag(dataset, tmp_path):
    extra = write_clean_fixture(dataset, tmp_path / "root")
    assert run_convert(dataset, tmp_path / "root", tmp_path / "out", *extra, clip_length=6) == 0
    doc, _ = audit_dataset(tmp_path / "out")
    assert doc["frames_checked"] > 0 and doc["per_check"]["reprojection"]["frames"] > 0
    assert doc["flags"] == [], [(f["frame_index"], f["check"], f["value"], f["threshold"]) for f in doc["flags"]]


def test_every_converter_has_a_clean_fixture():
    """The calibration sweep (bench/audit.py --clean) and this file's false-alarm test cover every registered
    converter: a converter added without a clean fixture fails here, not silently outside the sweep."""
    from datagen.converters import REGISTRY
    from datagen.synthetic.native.catalog import STATIC_DATASETS

    assert sorted(DATASETS) == sorted(set(REGISTRY) - {"synthetic"})
    assert set(STATIC_DATASETS) <= set(OWN_SCENE) <= set(DATASETS)
    assert len(CLEAN) == len(DATASETS) - len(OWN_SCENE) - 1  # PointOdyssey's is the clean copy above


def test_workers_and_parts_give_the_same_flags(defective, tmp_path):
    one, _ = audit_dataset(defective)
    two, _ = audit_dataset(defective, workers=2)
    assert one["flags"] == two["flags"] and one["per_check"] == two["per_check"] and len(one["flags"]) > 0
    parts = [audit_dataset(defective, part=(i, 2))[0] for i in range(2)]
    assert [p["scenes"] for p in parts] == [1, 1] and sum(p["frames_checked"] for p in parts) == 2 * T
    assert sorted(map(json.dumps, parts[0]["flags"] + parts[1]["flags"])) == sorted(map(json.dumps, one["flags"]))
    # the CLI writes the parts beside the shards and merges them into one audit.json
    for i in range(2):
        assert audit_main([str(defective), "--part", f"{i}/2"]) == 0
    assert audit_main([str(defective), "--merge", "--out", str(tmp_path / "merged.json")]) == 0
    merged = json.loads((tmp_path / "merged.json").read_text())
    assert sorted(json.dumps(f, sort_keys=True) for f in merged["flags"]) == sorted(
        json.dumps(f, sort_keys=True) for f in one["flags"]
    )
    assert (
        merged["frames_checked"] == 2 * T
        and merged["per_check"]["track_projection"]["max"] == one["per_check"]["track_projection"]["max"]
    )
    for f in defective.glob("audit-part*"):
        f.unlink()


def test_a_dynamic_mask_on_still_surfaces_is_flagged_at_its_frame(scene, tmp_path):
    """OmniWorld-Game's dynamic masks are files of their own (gdino_mask/), beside the flow its converter
    turns into two-frame tracks. At frame 6 the static world in the top half of the image is marked
    dynamic too (a box-like mask): the tracks there never move, and only that frame is flagged."""
    bad_frame = 6
    bad = dataclasses.replace(scene, dynamic=scene.dynamic.copy())
    world = (scene.inst[bad_frame] == 0) & (scene.depth_z[bad_frame] > 0)
    world[H // 2 :] = False
    bad.dynamic[bad_frame] |= world
    extra = write_clean_fixture("omniworld_game", tmp_path / "root", scene=bad)
    assert (
        run_convert("omniworld_game", tmp_path / "root", tmp_path / "out", *extra, "--flow-stride", "2", clip_length=L)
        == 0
    )
    doc, _ = audit_dataset(tmp_path / "out")
    assert {(f["frame_index"], f["check"]) for f in doc["flags"]} == {(bad_frame, "dynamic_still")}
    # the other frames' values were computed (not NaN) and are those of a clean mask
    assert doc["per_check"]["dynamic_still"]["frames"] >= T - 4 and doc["per_check"]["dynamic_still"]["median"] == 0.0


def _still_frames(inst_moves: bool, L: int = 3):
    """Three frames of a plane at z = 2 m seen by a camera at rest (24x32 px: every pixel is a grid sample):
    columns 16.. show instance 1, the rest the static world (id 0). The dynamic bit is set on instance 1 and
    on rows 0..5 of the static world. Instance 1 moves 10 cm per frame along x, or stays put."""
    Hs, Ws = 24, 32
    K = geometry.make_K(30.0, 30.0, 15.5, 11.5)
    inst = np.zeros((Hs, Ws), np.uint16)
    inst[:, 16:] = 1
    mask = np.full((Hs, Ws), MASK_VALID, np.uint8)
    mask[:, 16:] |= MASK_DYNAMIC
    mask[:6, :16] |= MASK_DYNAMIC
    frames = []
    for t in range(L):
        P = np.eye(4)
        P[0, 3] = 0.1 * t if inst_moves else 0.0
        f = checks._Frame(
            f"k{t}", t, K, np.eye(4), Hs, Ws, {1: P}, depth=np.full((Hs, Ws), 2.0, np.float32), mask=mask, inst=inst
        )
        checks._prepare(f, {})
        frames.append(f)
    return frames


def test_dynamic_still_counts_the_still_points_marked_dynamic():
    """By hand: 6 x 16 = 96 static-world pixels and 24 x 16 = 384 instance pixels carry the dynamic bit; the
    static world never moves, instance 1 moves 10 cm per frame (5 % of its depth) or not at all."""
    moving = _still_frames(inst_moves=True)
    assert checks.still_dynamic(moving)[1] == pytest.approx(96 / (96 + 384))
    still = _still_frames(inst_moves=False)
    assert checks.still_dynamic(still)[1] == pytest.approx(1.0)
    # tracks: 40 visible tracks at dynamic pixels of instance 1; 10 of them never move over the clip
    for f in moving:
        f.inst = None  # tracks only (the grid needs instance ids)
    n = 40
    uv = np.stack([np.linspace(17, 30, n), np.linspace(1, 22, n)], 1).astype(np.float32)
    xyz0 = np.concatenate([(uv - [15.5, 11.5]) / 30.0 * 2.0, np.full((n, 1), 2.0)], 1)
    for t, f in enumerate(moving):
        xyz = xyz0 + np.where(np.arange(n)[:, None] < 10, 0.0, [0.01 * t, 0.0, 0.0])  # 30 move 1 cm per frame
        f.tracks = {"xyz": xyz.astype(np.float32), "uv": uv, "visible": np.ones(n, bool), "valid": np.ones(n, bool)}
        checks._prepare(f, {})
    assert checks.still_dynamic(moving)[0] == pytest.approx(10 / 40)
    # 5 moving tracks unknown at frames 1 and 2 (xyz unspecified there: inf): no motion known from frame 0
    for f in moving[1:]:
        f.tracks["valid"][30:35] = False
        f.tracks["xyz"][30:35] = np.inf
    with np.errstate(all="raise"):
        assert checks.still_dynamic(moving)[0] == pytest.approx(10 / 35)


def test_an_s3_dataset_is_audited_like_its_local_copy(defective, s3_bucket, capsys):
    """The PointOdyssey dataset with defects, uploaded to a real S3 server (moto, 127.0.0.1): the same flags
    and statistics as the local copy; audit.json and the parts go to the bucket, and --merge reads them there."""
    url = f"{s3_bucket}/po"
    upload_tree(defective, url)
    local, _ = audit_dataset(defective)
    remote, _ = audit_dataset(url)
    assert remote == local and len(local["flags"]) > 0
    assert audit_dataset(url, workers=2)[0] == local  # worker processes open their own connections
    assert audit_main([url]) == 0
    assert json.loads(object_bytes(f"{url}/audit.json")) == json.loads(json.dumps(local))
    for i in range(2):
        assert audit_main([url, "--part", f"{i}/2"]) == 0
    assert audit_main([url, "--merge", "--out", f"{url}/merged.json"]) == 0
    merged = json.loads(object_bytes(f"{url}/merged.json"))
    assert merged["frames_checked"] == 2 * T and len(merged["flags"]) == len(local["flags"])
    with pytest.raises(SystemExit) as e:
        audit_main([f"{s3_bucket}/nothing"])
    assert e.value.code == 2 and "no index.json" in capsys.readouterr().err


def test_index_and_shard_disagreeing_on_a_scene_is_an_error(defective, tmp_path, capsys):
    """index.json names each shard's scene, so the audit reads no shard to find them; a shard whose clips
    belong to another scene than its entry names fails loudly, naming the shard, instead of being skipped."""
    import shutil

    copy = tmp_path / "po"
    shutil.copytree(defective, copy)
    idx = json.loads((copy / "index.json").read_text())
    victim = idx["shards"][0]
    other = next(s["scene"] for s in idx["shards"] if s["scene"] != victim["scene"])
    victim["scene"] = other
    (copy / "index.json").write_text(json.dumps(idx))
    assert audit_main([str(copy), "--out", str(tmp_path / "a.json")]) == 1
    err = capsys.readouterr().err
    assert victim["path"] in err and "index.json names" in err
    # an entry without a scene (a tar indexed from elsewhere) is scanned for its clips' scenes instead
    del victim["scene"]
    (copy / "index.json").write_text(json.dumps(idx))
    doc, _ = audit_dataset(copy)
    ref, _ = audit_dataset(defective)
    assert doc == ref


def test_report_plots_the_most_flagged_scenes_and_summarises_the_rest(tmp_path):
    """Three flagged scenes (3, 2 and 1 flagged frames) and a clean one, max_plots=2: the two most flagged
    get a plot and their flag tables, the third a summary row, the clean one nothing."""
    from datagen.audit.driver import SceneAudit
    from datagen.audit.report import write_report

    def scene(name, bad):
        L = 6
        values = {c: np.zeros(L) for c in checks.CHECKS}
        values["reprojection"][list(bad)] = 0.5
        clip = checks.ClipResiduals(name, [f"ds/{name}/c00000_f{i:05d}" for i in range(L)], list(range(L)), values)
        flags = [
            {
                "scene": name,
                "key": clip.keys[i],
                "frame_index": i,
                "check": "reprojection",
                "value": 0.5,
                "threshold": 0.01,
            }
            for i in bad
        ]
        return SceneAudit(name, L, flags, {"reprojection": 0.01}, [clip])

    results = [scene("a_one", [1]), scene("b_three", [0, 2, 4]), scene("c_clean", []), scene("d_two", [3, 5])]
    flags = [f for r in results for f in r.flags]
    doc = {"dataset": "ds", "scenes": 4, "frames_checked": 24, "flags": flags, "flagged_frames": 6}
    doc["per_check"] = thresholds.check_statistics(
        {"reprojection": [r.clips[0].values["reprojection"] for r in results]}, flags
    )
    pngs = write_report(doc, results, tmp_path / "audit.md", max_plots=2)
    assert [p.name for p in pngs] == ["audit_b_three.png", "audit_d_two.png"] and all(
        p.stat().st_size > 1000 for p in pngs
    )
    md = (tmp_path / "audit.md").read_text()
    assert "### b_three" in md and "### d_two" in md and "### a_one" not in md and "c_clean" not in md
    assert "| a_one | 1 | reprojection |" in md.split("## Other flagged scenes")[1]
    assert md.count("| ds/") == 5  # the flag rows of the plotted scenes only
    assert not (tmp_path / "audit_a_one.png").exists()


def test_cli_refuses_what_is_not_a_converted_dataset(tmp_path, capsys):
    for argv in ([str(tmp_path / "missing")], [str(tmp_path)]):
        with pytest.raises(SystemExit) as e:
            audit_main(argv)
        assert e.value.code == 2
    assert "no index.json" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        audit_main([str(tmp_path), "--part", "2/2"])


def test_interpolated_depth_is_exact_on_a_plane_and_refuses_edges():
    K = geometry.make_K(40.0, 40.0, 15.5, 11.5)
    n, d0 = np.array([0.2, -0.3, 1.0]), 3.0  # plane n . X = d0 in the camera
    rays = geometry.ray_directions(K, 24, 32, normalize=False)
    depth = d0 / (rays @ n)
    uv = np.array([[3.3, 4.7], [20.25, 10.5], [30.9, 22.1]])
    ray_uv = np.concatenate([uv, np.ones((3, 1))], 1) @ np.linalg.inv(K).T
    z, ok = checks.sample_inverse_depth(1.0 / depth, uv)
    np.testing.assert_allclose(z, d0 / (ray_uv @ n), rtol=1e-12)
    assert ok.all()
    inv = 1.0 / depth
    inv[:, 21:] *= 0.5  # a depth edge between columns 20 and 21
    _, ok = checks.sample_inverse_depth(inv, np.array([[20.5, 5.0], [10.0, 5.0], [-0.1, 3.0], [np.nan, 1.0]]))
    assert ok.tolist() == [False, True, False, False]


def test_thresholds_are_robust_with_floors():
    rule = Rule(floor=0.01, k=6.0)
    assert robust_threshold(np.zeros(10), rule) == 0.01
    v = np.r_[np.full(9, 0.1) + np.linspace(-0.01, 0.01, 9), 5.0]  # one outlier does not move it
    mad = np.median(np.abs(v - np.median(v)))
    assert robust_threshold(v, rule) == pytest.approx(np.median(v) + 6 * 1.4826 * mad)
    assert robust_threshold(np.full(3, np.nan), rule) == 0.01
    assert not RULES["principal_point"].robust and RULES["focal"].low == 5.0


def test_intrinsics_checks_against_analytic_values():
    f = checks._Frame("k", 0, geometry.make_K(50.0, 100.0, 70.0, 11.5), np.eye(4), 24, 32, {})
    pp, hfov, aspect = checks._intrinsics(f)
    assert pp == pytest.approx((70.0 - 15.5) / 16.0) and pp > RULES["principal_point"].floor  # cx outside
    assert hfov == pytest.approx(np.degrees(2 * np.arctan(16.0 / 50.0)))
    assert aspect == pytest.approx(np.log(2.0))


def test_lean_median_is_the_median():
    """checks._median (used for every residual) against hand-computed medians and np.median."""
    assert checks._median(np.array([3.0])) == 3.0
    assert checks._median(np.array([4.0, 1.0])) == 2.5
    assert checks._median(np.array([5.0, np.inf, 1.0])) == 5.0  # misses count as +inf
    assert checks._median(np.array([2.0, 1.0, np.inf, np.inf])) == np.inf
    assert np.isnan(checks._median(np.array([1.0, np.nan, 2.0])))
    rng = np.random.default_rng(0)
    for n in (2, 3, 100, 101):
        x = rng.standard_normal(n)
        assert checks._median(x) == np.median(x) == np.sort(x)[(n - 1) // 2 : n // 2 + 1].mean()
