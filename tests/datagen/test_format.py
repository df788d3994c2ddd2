"""Shard writer and reader on hand-built frames: refusals, atomicity, lossless fields, plain readers."""

import io
import json
import tarfile

import numpy as np
import pytest

from datagen import geometry as g
from datagen.format import (
    ClipSample,
    Coverage,
    FormatError,
    FrameSample,
    SampleError,
    SceneWriter,
    Tracks,
    iter_clips,
    make_key,
)
from datagen.format.codecs import decode_exr, encode_exr

FIELDS = ("frame.json", "rgb.png", "depth.exr", "mask.png", "inst.png", "tracks.npz", "doppler.exr")
COV = Coverage.of(rgb="dense", depth="dense", intrinsics="dense", pose="dense", scene_flow="dense", tracks="sparse")


def frame(t=0, H=12, W=16, seed=0):
    rng = np.random.default_rng(seed + t)
    depth = rng.uniform(1, 5, (H, W)).astype(np.float32)
    depth[0, :3] = 0
    inst = np.zeros((H, W), np.uint16)
    inst[4:8, 4:8] = 7
    T = np.eye(4)
    T[:3, 3] = [0.1 * t, 0, 0]
    obj = np.eye(4)
    obj[:3, 3] = [0, 0.2 * t, 3]
    n = 5
    return FrameSample(
        rgb=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
        K_pix=g.make_K(20, 20, 7.5, 5.5),
        world_from_cam=T,
        frame_index=t,
        timestamp=0.1 * t,
        depth_z=depth,
        inst=inst,
        instance_poses={7: obj},
        tracks=Tracks(
            xyz=rng.normal(size=(n, 3)).astype(np.float32),
            uv=rng.uniform(0, 10, (n, 2)).astype(np.float32),
            visible=np.array([1, 1, 0, 1, 0], bool),
            valid=np.array([1, 1, 1, 1, 0], bool),
        ),
        doppler=np.full((H, W), np.nan, np.float32),
        covisibility={},
    )


def write(tmp_path, clips, fields=FIELDS, **kw):
    with SceneWriter(tmp_path, "toy", "scene-a", fields, COV, **kw) as w:
        for c in clips:
            w.add_clip(c)
    return w.shards


def test_round_trip_lossless_fields_bit_exact(tmp_path):
    frames = [frame(t) for t in range(3)]
    shards = write(tmp_path, [ClipSample(0, frames)])
    assert len(shards) == 1 and shards[0].frames == 3
    clips = list(iter_clips(tmp_path / shards[0].path))
    assert len(clips) == 1 and len(clips[0]) == 3
    for i, f in enumerate(frames):
        d = clips[0].frame(i, ["rgb", "depth", "mask", "inst", "tracks", "doppler"])
        np.testing.assert_array_equal(d["rgb"], f.rgb)
        np.testing.assert_array_equal(d["depth"], f.depth_z)
        assert d["depth"].dtype == np.float32
        np.testing.assert_array_equal(d["inst"], f.inst)
        np.testing.assert_array_equal(d["mask"], (f.depth_z > 0).astype(np.uint8))
        for k, a in f.tracks.arrays().items():
            np.testing.assert_array_equal(d["tracks"][k], a)
        assert np.all(np.isnan(d["doppler"]))
        m = d["meta"]
        np.testing.assert_array_equal(m["K"], f.K_pix)
        np.testing.assert_array_equal(m["cam2world"], f.world_from_cam)
        np.testing.assert_array_equal(m["instance_poses"][7], f.instance_poses[7])
        assert m["timestamp"] == f.timestamp and m["frame_index"] == i


def test_scene_flow_from_shards_rigid_and_tracks(tmp_path):
    frames = [frame(t) for t in range(2)]
    frames[0].tracks.uv[0] = (1.0, 0.0)  # track 0 sits on pixel (row 0, col 1), which has no depth
    shards = write(tmp_path, [ClipSample(0, frames)])
    clip = next(iter_clips(tmp_path / shards[0].path))
    flow, valid = clip.scene_flow(0, 1)
    f0 = frames[0]
    # static world (id 0): zero; instance 7 moved +0.2 m in y; invalid depth pixels: invalid unless a track
    np.testing.assert_allclose(flow[4:8, 4:8], np.broadcast_to([0, 0.2, 0], (4, 4, 3)), atol=1e-12)
    assert valid[4:8, 4:8].all()
    static = (f0.inst == 0) & (f0.depth_z > 0)
    assert np.all(flow[static] == 0) and valid[static].all()
    # track rows 0, 1, 3 are visible at 0 and valid at 1; their pixels carry xyz1 - xyz0 unless rigid covered them
    t0, t1 = f0.tracks, frames[1].tracks
    _, tv, tidx = g.track_scene_flow(t0.uv, t0.xyz, t1.xyz, t0.visible & t0.valid & t1.valid, 12, 16)
    assert tv.any()
    checked = 0
    for r, c in zip(*np.nonzero(tv & ~(f0.depth_z > 0))):
        n = tidx[r, c]
        np.testing.assert_array_equal(flow[r, c], (t1.xyz[n].astype(np.float64) - t0.xyz[n]))
        checked += 1
    assert checked >= 1 and valid[0, 1]  # the depth-less pixel gets track 0's motion (hand value)
    np.testing.assert_array_equal(flow[0, 1], t1.xyz[0].astype(np.float64) - t0.xyz[0])


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda f: f.depth_z.__setitem__((2, 2), np.nan), "depth_z"),
        (lambda f: setattr(f, "depth_z", f.depth_z[:-1]), "depth_z"),
        (lambda f: setattr(f, "depth_z", f.depth_z.astype(np.float16)), "depth_z"),
        (lambda f: setattr(f, "rgb", f.rgb[..., :2]), "rgb"),
        (lambda f: f.world_from_cam.__setitem__((0, 1), 0.3), "world_from_cam"),
        (lambda f: setattr(f, "world_from_cam", np.diag([1.0, 1, -1, 1])), "world_from_cam"),
        (lambda f: f.instance_poses[7].__setitem__((1, 1), 2.0), "instance_poses"),
        (lambda f: setattr(f, "inst", f.inst.astype(np.int32)), "inst"),
        (lambda f: setattr(f.tracks, "xyz", f.tracks.xyz.astype(np.float64)), "tracks"),
        (lambda f: setattr(f, "K_pix", np.eye(2)), "K_pix"),
        (lambda f: f.K_pix.__setitem__((1, 0), 0.5), "K_pix"),
        (lambda f: setattr(f, "mask", np.full(f.depth_z.shape, 16, np.uint8)), "mask"),
        (lambda f: setattr(f, "doppler", np.full(f.depth_z.shape, np.inf, np.float32)), "doppler"),
    ],
)
def test_writer_refuses_bad_samples_naming_the_field(tmp_path, mutate, field):
    f = frame()
    mutate(f)
    with pytest.raises(SampleError, match=f"field '{field}'"):
        write(tmp_path, [ClipSample(0, [f])])
    assert not list((tmp_path / "shards").glob("*.tar")), "no shard may look complete after a refused sample"


def test_writer_refuses_a_depthless_frame_whose_mask_has_the_valid_bit(tmp_path):
    fields = ("frame.json", "rgb.png", "mask.png")
    f = frame()
    f.depth_z = f.inst = f.tracks = f.doppler = None
    f.instance_poses = {}
    f.mask = np.zeros((12, 16), np.uint8)
    f.mask[3, 4] = 1  # MASK_VALID without any depth
    assert f.problems() == [("mask", "valid bit set but the sample has no depth")]
    with pytest.raises(SampleError, match="field 'mask': valid bit set but the sample has no depth"):
        write(tmp_path, [ClipSample(0, [f])], fields=fields)
    assert not list((tmp_path / "shards").glob("*.tar"))
    f.mask[3, 4] = 4  # other bits are fine without depth
    assert write(tmp_path, [ClipSample(0, [f])], fields=fields)[0].frames == 1


def test_problems_lists_every_violation_and_validate_raises_the_first():
    f = frame()
    f.depth_z[2, 2] = -1.0
    f.doppler[0, 0] = np.inf
    f.tracks.visible[4] = True  # row 4 is not valid
    assert [name for name, _ in f.problems()] == ["depth_z", "tracks", "doppler"]
    with pytest.raises(SampleError, match="field 'depth_z': negative depth"):
        f.validate()
    g1 = frame(1)
    g1.tracks = Tracks(**{k: a[:3] for k, a in g1.tracks.arrays().items()})
    clip = ClipSample(0, [frame(0), g1], kind="sequence")
    assert clip.problems() == [
        (None, None, "clip kind 'sequence' not in ('video', 'multiview')"),
        (1, "tracks", "3 rows, frame 0 has 5 (tracks must be clip-aligned)"),
    ]
    with pytest.raises(SampleError, match="^c: clip kind 'sequence'"):
        clip.validate("c")
    clip.kind = "video"
    with pytest.raises(SampleError, match="^c frame 1: field 'tracks': 3 rows, frame 0 has 5"):
        clip.validate("c")


def test_keys_refuse_dots_and_field_set_mismatch(tmp_path):
    with pytest.raises(ValueError, match="no dots"):
        make_key("toy", "scene.v1", 0, 0)
    with pytest.raises(ValueError, match="no dots"):
        SceneWriter(tmp_path, "toy", "a.b", FIELDS, COV)
    f = frame()
    f.doppler = None
    with pytest.raises(SampleError, match="doppler.exr"):
        write(tmp_path, [ClipSample(0, [f])])


def test_exr_never_half_and_float32_exact():
    a = np.array([[1e-8, 123456.789, 0.0]], np.float32)
    np.testing.assert_array_equal(decode_exr(encode_exr(a), "d"), a)
    with pytest.raises(ValueError, match="float32"):
        encode_exr(a[:, 2:].astype(np.float16))


def test_interrupted_write_leaves_no_complete_shard(tmp_path):
    with pytest.raises(RuntimeError):
        with SceneWriter(tmp_path, "toy", "scene-a", FIELDS, COV, max_shard_bytes=1) as w:
            w.add_clip(ClipSample(0, [frame(0)]))
            w.add_clip(ClipSample(1, [frame(1)]))  # closes shard 0, opens shard 1
            raise RuntimeError("killed mid-scene")
    assert list((tmp_path / "shards").iterdir()) == []


def test_clips_never_straddle_shards(tmp_path):
    clips = [ClipSample(c, [frame(t, seed=c) for t in range(3)]) for c in range(4)]
    shards = write(tmp_path, clips, max_shard_bytes=3000)
    assert len(shards) > 1
    seen = []
    for s in shards:
        ids = [c.clip_id for c in iter_clips(tmp_path / s.path)]
        seen += ids
        assert s.clips == len(ids)
    assert seen == [0, 1, 2, 3]


def test_deterministic_bytes(tmp_path):
    a = write(tmp_path / "a", [ClipSample(0, [frame(0), frame(1)])])
    b = write(tmp_path / "b", [ClipSample(0, [frame(0), frame(1)])])
    assert a[0].sha256 == b[0].sha256


def test_reader_rejects_corrupt_members(tmp_path):
    shards = write(tmp_path, [ClipSample(0, [frame(0)])])
    src = tmp_path / shards[0].path
    members = []
    with tarfile.open(src) as tf:
        for info in tf:
            members.append((info.name, tf.extractfile(info).read()))

    def rewrite(name_pred, fn, dst):
        with tarfile.open(dst, "w") as tf:
            for name, data in members:
                if name_pred(name):
                    data = fn(data)
                info = tarfile.TarInfo(name)
                info.size = len(data)
                tf.addfile(info, io.BytesIO(data))

    rewrite(lambda n: n.endswith("depth.exr"), lambda d: d[: len(d) // 2], tmp_path / "bad1.tar")
    clip = next(iter_clips(tmp_path / "bad1.tar"))
    with pytest.raises(FormatError, match="depth.exr"):
        clip.frame(0, ["depth"])

    def bad_conventions(d):
        m = json.loads(d)
        m["conventions"]["pose"] = "world2cam"
        return json.dumps(m).encode()

    rewrite(lambda n: n.endswith("frame.json"), bad_conventions, tmp_path / "bad2.tar")
    with pytest.raises(FormatError, match="conventions"):
        next(iter_clips(tmp_path / "bad2.tar")).meta(0)


def test_plain_webdataset_and_stdlib_read_the_shard(tmp_path):
    import webdataset as wds

    frames = [frame(t) for t in range(2)]
    shards = write(tmp_path, [ClipSample(0, frames)])
    path = str(tmp_path / shards[0].path)
    # decode nothing with webdataset's defaults: raw bytes per field, grouped by key
    samples = list(wds.WebDataset(path, shardshuffle=False))
    assert [s["__key__"] for s in samples] == ["toy/scene-a/c00000_f00000", "toy/scene-a/c00000_f00001"]
    assert set(samples[0]) - {"__key__", "__url__", "__local_path__"} == set(FIELDS)
    meta = json.loads(samples[1]["frame.json"])
    np.testing.assert_array_equal(np.array(meta["cam2world"]), frames[1].world_from_cam)
    with np.load(io.BytesIO(samples[1]["tracks.npz"]), allow_pickle=False) as z:
        np.testing.assert_array_equal(z["xyz"], frames[1].tracks.xyz)
    # the standard library alone: tar members are named <key>.<field>
    with tarfile.open(path) as tf:
        names = tf.getnames()
    assert "toy/scene-a/c00000_f00001.depth.exr" in names


def test_truncated_shard_at_a_member_boundary_is_detected(tmp_path):
    shards = write(tmp_path, [ClipSample(0, [frame(t) for t in range(3)])])
    src = tmp_path / shards[0].path
    with tarfile.open(src) as tf, tarfile.open(tmp_path / "cut.tar", "w") as out:
        for info in tf:
            if "_f00002." in info.name:
                break  # drop the last frame: a tar cut after a whole member
            out.addfile(info, tf.extractfile(info))
    with pytest.raises(FormatError, match="clip_length 3"):
        list(iter_clips(tmp_path / "cut.tar"))


def test_writer_counts_bytes_per_field(tmp_path):
    with SceneWriter(tmp_path, "toy", "scene-a", FIELDS, COV) as w:
        w.add_clip(ClipSample(0, [frame(0), frame(1)]))
    with tarfile.open(tmp_path / w.shards[0].path) as tf:
        sizes = {}
        for m in tf:
            f = m.name.rpartition("/")[2].partition(".")[2]
            sizes[f] = sizes.get(f, 0) + m.size
    assert w.bytes_by_field == sizes
    assert w.bytes_per_frame() == {k: round(v / 2) for k, v in sorted(sizes.items())}


@pytest.mark.parametrize("compression", ["zip", "zstd"])
def test_exr_compressions_are_lossless_and_named_in_the_file(compression):
    import OpenEXR

    rng = np.random.default_rng(0)
    a = rng.uniform(0.5, 80, (37, 53)).astype(np.float32)
    a[3, :7] = 0
    b = np.full((4, 4), np.nan, np.float32)
    for img in (a, b):
        data = encode_exr(img, compression=compression)
        np.testing.assert_array_equal(decode_exr(data, "d"), img)
        with OpenEXR.File(io.BytesIO(data)) as f:
            expected = {"zip": OpenEXR.ZIP_COMPRESSION, "zstd": OpenEXR.ZSTD_COMPRESSION}[compression]
            assert f.header()["compression"] == expected
    with pytest.raises(ValueError, match="compression"):
        encode_exr(a, compression="pxr24")  # lossy for float32: never offered


def test_writer_zstd_shards_read_back_identically(tmp_path):
    frames = [frame(0), frame(1)]
    with SceneWriter(tmp_path, "toy", "scene-a", FIELDS, COV, exr_compression="zstd") as w:
        w.add_clip(ClipSample(0, frames))
    clip = next(iter_clips(tmp_path / w.shards[0].path))
    for i, f in enumerate(frames):
        d = clip.frame(i, ["depth", "doppler"])
        np.testing.assert_array_equal(d["depth"], f.depth_z)
        np.testing.assert_array_equal(d["doppler"], f.doppler)
    with pytest.raises(ValueError, match="exr_compression"):
        SceneWriter(tmp_path, "toy", "scene-b", FIELDS, COV, exr_compression="lzw")


def test_mask_bits_by_hand():
    """The mask.png bit field from boolean maps (docs/format.md: 1 valid, 2 dynamic, 4 sky, 8 image invalid)."""
    from datagen.format import mask_bits

    valid = np.array([[1, 1, 0, 0]], bool)
    dynamic = np.array([[1, 0, 0, 0]], bool)
    sky = np.array([[0, 0, 1, 0]], bool)
    bad = np.array([[0, 0, 0, 1]], bool)
    m = mask_bits(valid, dynamic=dynamic, sky=sky, image_invalid=bad)
    assert m.dtype == np.uint8 and m.tolist() == [[3, 1, 4, 8]]
    assert mask_bits(valid).tolist() == [[1, 1, 0, 0]]
