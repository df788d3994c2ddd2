"""python -m datagen.inspect on hand-built shards: sheet layout, flow tile against the known motion, GLB
points against an independent unprojection, datasets without optional fields, error exits."""

import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from s3_testlib import upload_tree

from datagen import geometry as g
from datagen.format import ClipSample, Coverage, FrameSample, SceneWriter, Tracks, iter_clips
from datagen.format.index import build_index, scene_record_path, write_json_atomic
from datagen.inspect import colors as C
from datagen.inspect import flow_vectors, load_clip, main, render_sheet
from datagen.inspect.sheet import CBAR_BAR_H, GAP, LABEL_H, MAX_WIDTH

REPO = Path(__file__).resolve().parents[2]
H, W, T = 24, 32, 3
K = g.make_K(30.0, 28.0, 15.5, 11.5)
# the 256 px default tile is lowered to keep the six columns and the row labels within 1,600 px: a 32 px wide
# frame is upscaled 7x (8x would make the sheet 6 * 256 + 5 * 2 px plus the labels)
UP = 7
MOVING, STILL = 7, 9  # instance 7 moves +0.1 m in y per frame, instance 9 stays put
FIELDS = ("frame.json", "rgb.png", "depth.exr", "mask.png", "inst.png", "tracks.npz", "doppler.exr")
COV = Coverage.of(
    rgb="dense",
    depth="dense",
    intrinsics="dense",
    pose="dense",
    scene_flow="dense",
    doppler="dense",
    dynamic_mask="dense",
    tracks="sparse",
)
TRACK_UV = np.array([[5, 6], [20, 3], [30, 20], [-3, 4]], np.float32)
TRACK_VIS = np.array([1, 1, 0, 0], bool)


def world_from_cam(t):
    a = 0.05 * t  # a small yaw and a sideways move per frame
    T_ = np.eye(4)
    T_[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T_[:3, 3] = [0.1 * t, -0.05 * t, 0.2]
    return T_


def frame(t, seed=0, full=True):
    rng = np.random.default_rng(seed * 100 + t)
    depth = rng.uniform(3, 5, (H, W)).astype(np.float32)
    depth[0, :4] = 0
    inst = np.zeros((H, W), np.uint16)
    inst[8:14, 10:18] = MOVING
    inst[16:22, 2:8] = STILL
    depth[inst > 0] = 2.0
    mask = ((depth > 0) * 1 + (inst == MOVING) * 2).astype(np.uint8)
    obj7, obj9 = np.eye(4), np.eye(4)
    obj7[:3, 3] = [0, 0.1 * t, 3]
    obj9[:3, 3] = [1, 0, 3]
    doppler = rng.normal(0, 0.3, (H, W)).astype(np.float32)
    doppler[:, :5] = np.nan
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    if not full:
        return FrameSample(rgb=rgb, K_pix=K, world_from_cam=world_from_cam(t), frame_index=t, timestamp=0.1 * t)
    return FrameSample(
        rgb=rgb,
        K_pix=K,
        world_from_cam=world_from_cam(t),
        frame_index=t,
        timestamp=0.1 * t,
        depth_z=depth,
        mask=mask,
        inst=inst,
        instance_poses={MOVING: obj7, STILL: obj9},
        tracks=Tracks(
            xyz=rng.normal(size=(4, 3)).astype(np.float32),
            uv=TRACK_UV.copy(),
            visible=TRACK_VIS.copy(),
            valid=np.ones(4, bool),
        ),
        doppler=doppler,
    )


def write_shard(out, frames_by_clip, fields=FIELDS, coverage=COV):
    with SceneWriter(out, "toy", "scene-a", fields, coverage) as w:
        for c, frames in enumerate(frames_by_clip):
            w.add_clip(ClipSample(c, frames))
    return out / w.shards[0].path, w.shards


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    d = tmp_path_factory.mktemp("toy")
    frames = [frame(t) for t in range(T)]
    shard, shards = write_shard(d, [frames, [frame(t, seed=1) for t in range(2)]])
    return d, shard, shards, frames


def read_png(p):
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    assert img is not None, p
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def per_pixel(tile):
    """An UP x upscaled tile back at frame resolution, checking every UP x UP block is uniform."""
    small = tile[::UP, ::UP]
    np.testing.assert_array_equal(np.repeat(np.repeat(small, UP, 0), UP, 1), tile)
    return small


def centres(tile):
    """The centre pixel of every UP x UP block of an upscaled tile: the frame-resolution values (a hatch varies
    inside a block)."""
    return tile[UP // 2 :: UP, UP // 2 :: UP]


def test_sheet_layout_and_tiles(toy, tmp_path, capsys):
    _, shard, _, frames = toy
    out, glb = tmp_path / "sheet.png", tmp_path / "cloud.glb"
    assert main([str(shard), "--out", str(out), "--glb", str(glb)]) == 0
    printed = capsys.readouterr().out
    assert str(out) in printed and str(glb) in printed
    img = read_png(out)
    sheet, lay = render_sheet(load_clip(shard, 0)[0], (0, T - 1), title=f"(#0 of 2 in {shard.name})")
    np.testing.assert_array_equal(sheet[..., :3], img)  # the CLI writes what render_sheet draws
    th, tw = H * UP, W * UP
    assert (lay.tile_h, lay.tile_w, lay.rows) == (th, tw, T)
    assert (
        img.shape
        == (lay.header_h + T * (LABEL_H + th) + (T - 1) * GAP + lay.footer_h, lay.row_label_w + 6 * tw + 5 * GAP, 3)
        and img.shape[1] <= MAX_WIDTH
    )
    assert lay.size == img.shape[:2]

    f0 = frames[0]
    valid = f0.depth_z > 0
    moved = valid & (f0.inst == MOVING)
    # scene flow in every row: row r shows f_r -> f2 (row 2: f2 -> f0), one scale for all rows; instance 7
    # moves 0.1 m per frame, so |flow| is 0.2, 0.1 and 0.2 m: the scale (p99) is 0.2; zero flow dark purple;
    # no flow (invalid depth) the grey hatch, never black
    top, half = C.cmap_color(1.0, cv2.COLORMAP_VIRIDIS), C.cmap_color(0.5, cv2.COLORMAP_VIRIDIS)
    zero = C.cmap_color(0.0, cv2.COLORMAP_VIRIDIS)
    assert len({top, half, zero}) == 3 and zero != (0, 0, 0)
    for r, colour in ((0, top), (1, half), (2, top)):
        fr = frames[r]
        ok, mv = fr.depth_z > 0, (fr.depth_z > 0) & (fr.inst == MOVING)
        flow = centres(lay.tile(img, r, "flow"))
        assert np.abs(flow[mv].astype(int) - colour).max() <= 3, r  # one colour level: float32 poses
        assert np.all(flow[ok & ~mv] == zero), r
        assert np.all(C.is_hatch(flow[~ok])) and not C.is_hatch(flow[ok]).any(), r
    depth = centres(lay.tile(img, 0, "depth"))
    assert np.all(C.is_hatch(depth[~valid])) and not C.is_hatch(depth[valid]).any()
    inst = per_pixel(lay.tile(img, 0, "inst"))
    assert np.all(inst[f0.inst == 0] == C.STATIC_ID)
    # one colour per object of the clip, in sorted id order: 7 -> the first palette colour, 9 -> the second
    assert np.all(inst[f0.inst == MOVING] == C.PALETTE[0]) and np.all(inst[f0.inst == STILL] == C.PALETTE[1])
    mask = per_pixel(lay.tile(img, 0, "mask"))
    legend = {name: color for name, _, color in C.MASK_LEGEND}
    assert np.all(mask[moved] == legend["dynamic"]) and np.all(mask[valid & ~moved] == legend["valid"])
    assert np.all(mask[~valid] == 0)
    dop = centres(lay.tile(img, 0, "doppler"))  # unknown v_r (NaN): the hatch
    assert np.all(C.is_hatch(dop[:, :5])) and not C.is_hatch(dop[:, 5:]).any()
    # rgb: the frame, upscaled, with dots at the visible tracks (colour per track row)
    rgb = lay.tile(img, 0, "rgb")
    for n in np.nonzero(TRACK_VIS)[0]:
        u, v = (TRACK_UV[n] + 0.5) * UP - 0.5
        np.testing.assert_array_equal(rgb[int(round(v)), int(round(u))], C.id_color(n))
    np.testing.assert_array_equal(rgb[H * UP - 4, W * UP - 4], f0.rgb[H - 1, W - 1])


def assert_text_inside(lay, shape):
    """Every text box lies inside the canvas, none was cut short ('..') and no two overlap."""
    assert lay.texts
    for t in lay.texts:
        assert 0 <= t.x0 and t.x1 <= shape[1] and 0 <= t.y0 and t.y1 <= shape[0], t
        assert not t.truncated, t
    for i, a in enumerate(lay.texts):
        for b in lay.texts[i + 1 :]:
            assert min(a.x1, b.x1) <= max(a.x0, b.x0) or min(a.y1, b.y1) <= max(a.y0, b.y0), (a, b)


def test_sheet_labels_colour_bars_and_text_inside(toy):
    """Row labels (dataset, scene + clip, frame, the flow reference), every field name in full, colour bars
    with their ranges and units under depth / flow / Doppler, each text box inside the canvas."""
    _, shard, _, frames = toy
    clip = load_clip(shard, 0)[0]
    sheet, lay = render_sheet(clip, (1, 2), title="a title that must show in full")
    assert sheet.shape[1] <= MAX_WIDTH
    assert_text_inside(lay, sheet.shape)
    texts = [t.text for t in lay.texts]
    assert any("a title that must show in full" in t for t in texts)
    header = " ".join(t.text for t in lay.texts if t.y1 <= lay.header_h)
    for f in FIELDS:
        assert f.split(".")[0] in header.split("fields: ")[1], f
    for r in range(T):  # row labels: left of the tiles, within the row
        y0, y1 = lay.row_origin(r), lay.row_origin(r) + lay.pitch
        row = [t.text for t in lay.texts if t.x1 <= lay.row_label_w and y0 <= t.y0 and t.y1 <= y1]
        assert row[:3] == ["toy", "scene-a clip 0", f"frame f{r}"], row
        assert ("flow pair source" in row) == (r == 1) and ("flow pair target" in row) == (r == 2)
    # colour bars below the rows: depth over the clip's 2-98 percentile of valid depth, in metres
    valid = np.concatenate([f.depth_z[f.depth_z > 0] for f in frames])
    lo, hi = np.percentile(valid, [2, 98])
    foot = [t for t in lay.texts if t.y0 >= lay.size[0] - lay.footer_h]
    x_depth = lay.image_origin(0, 1)[1]
    depth_texts = [t.text for t in foot if x_depth <= t.x0 and t.x1 <= x_depth + lay.tile_w]
    assert depth_texts == [f"{lo:.3g}", f"{hi:.3g} m", "depth [m]"], depth_texts
    assert any(
        t.text.endswith(" units undeclared") for t in foot
    )  # the toy declares no doppler_units and any(t.text.startswith("|flow| f1->f2") for t in foot)
    y_bar = lay.size[0] - lay.footer_h + GAP + 2 + CBAR_BAR_H // 2
    x0, w = x_depth + 2, lay.tile_w - 4  # the bar: linear in the value from lo (left end) to hi (right end)
    for px in (x0 + 1, x0 + w // 2, x0 + w - 2):
        frac = (px - x0) / (w - 1)
        assert np.abs(sheet[y_bar, px].astype(int) - C.cmap_color(frac, cv2.COLORMAP_TURBO)).max() <= 8, px


def test_glb_points_and_flow_segments(toy, tmp_path):
    _, shard, _, frames = toy
    glb = tmp_path / "cloud.glb"
    assert main([str(shard), "--out", str(tmp_path / "s.png"), "--glb", str(glb), "--pair", "0", "2"]) == 0
    scene = trimesh.load(str(glb), force="scene")
    pts = scene.geometry["points"]
    assert isinstance(pts, trimesh.PointCloud)
    expect, colors = [], []
    for f in frames:  # independent unprojection: x = d K^-1 [u, v, 1], world = R x + t (row-major pixels)
        v, u = np.nonzero(f.depth_z > 0)
        expect.append(unproject(f, v, u))
        colors.append(f.rgb[v, u])
    expect = np.concatenate(expect)
    assert pts.vertices.shape == expect.shape == (sum(int((f.depth_z > 0).sum()) for f in frames), 3)
    np.testing.assert_allclose(pts.vertices, expect, rtol=1e-6, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(pts.colors)[:, :3], np.concatenate(colors))

    # one segment per moving pixel of the source frame, from its world point, by the instance's motion
    segs = scene.geometry["scene_flow"]
    V = np.asarray(segs.vertices).reshape(-1, 2, 3)
    v, u = np.nonzero((frames[0].depth_z > 0) & (frames[0].inst == MOVING))
    assert len(V) == len(v)
    np.testing.assert_allclose(V[:, 0], unproject(frames[0], v, u), rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(V[:, 1] - V[:, 0], np.broadcast_to([0, 0.2, 0], (len(V), 3)), atol=1e-5)


def unproject(f, v, u):
    d = f.depth_z[v, u].astype(np.float64)
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], axis=-1)
    Tw = f.world_from_cam
    return cam @ Tw[:3, :3].T + Tw[:3, 3]


def test_flow_vector_from_a_track_on_a_depthless_pixel_starts_at_the_track_point(tmp_path):
    frames = [frame(t, seed=2) for t in range(T)]
    frames[0].tracks.uv[0] = (2.0, 0.0)  # row 0, col 2: no depth there, so no rigid flow; the track defines it
    assert frames[0].depth_z[0, 2] == 0 and frames[0].tracks.visible[0]
    shard, _ = write_shard(tmp_path, [frames])
    starts, ends, n = flow_vectors(next(iter_clips(shard)), 0, 2)
    v, u = np.nonzero((frames[0].depth_z > 0) & (frames[0].inst == MOVING))
    assert n == len(starts) == len(ends) == 1 + len(v)
    # row-major pixel order: (0, 2) comes first; X_src is track 0's written xyz, the flow its xyz2 - xyz0
    x0, x2 = frames[0].tracks.xyz[0].astype(np.float64), frames[2].tracks.xyz[0].astype(np.float64)
    np.testing.assert_array_equal(starts[0], x0)
    np.testing.assert_array_equal(ends[0], x0 + (x2 - x0))
    np.testing.assert_allclose(starts[1:], unproject(frames[0], v, u), rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(ends[1:] - starts[1:], np.broadcast_to([0, 0.2, 0], (len(v), 3)), atol=1e-5)


def test_point_cap_subsamples(toy, tmp_path):
    _, shard, _, _ = toy
    glb = tmp_path / "c.glb"
    assert (
        main(
            [
                str(shard),
                "--out",
                str(tmp_path / "s.png"),
                "--glb",
                str(glb),
                "--max-points",
                "100",
                "--max-vectors",
                "10",
            ]
        )
        == 0
    )
    scene = trimesh.load(str(glb), force="scene")
    assert len(scene.geometry["points"].vertices) == 100
    assert 0 < len(np.asarray(scene.geometry["scene_flow"].vertices)) // 2 <= 10


def test_subprocess_dataset_folder_clip_and_pair(toy, tmp_path):
    d, _, shards, _ = toy
    write_json_atomic(scene_record_path(d, "scene-a"), {"status": "done", "shards": [s.to_json() for s in shards]})
    write_json_atomic(d / "index.json", build_index(d, "toy", None, list(FIELDS), COV.to_json()))
    out = tmp_path / "sub" / "sheet.png"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "datagen.inspect",
            str(d),
            "--out",
            str(out),
            "--clip",
            "1",
            "--pair",
            "1",
            "0",
            "--max-frames",
            "1",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and str(out) in r.stdout
    img = read_png(out)
    _, lay = render_sheet(load_clip(d / shards[0].path, 1)[0], (1, 0), max_frames=1)
    assert lay.frames == (1,) and img.shape[:2] == lay.size  # one row: the flow source f1


def test_an_s3_shard_or_dataset_is_inspected_like_a_local_one(toy, tmp_path, s3_bucket, capsys):
    """A shard object and a dataset prefix in a real S3 server (moto, 127.0.0.1) give the local shard's
    sheet, pixel for pixel; a URL that is neither names itself (exit 2)."""
    d, _, shards, _ = toy
    ds = tmp_path / "ds"
    (ds / "shards").mkdir(parents=True)
    for sh in shards:
        (ds / sh.path).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(d / sh.path, ds / sh.path)
    write_json_atomic(scene_record_path(ds, "scene-a"), {"status": "done", "shards": [x.to_json() for x in shards]})
    write_json_atomic(ds / "index.json", build_index(ds, "toy", None, list(FIELDS), COV.to_json()))
    local = tmp_path / "local.png"
    assert main([str(ds / shards[0].path), "--out", str(local), "--clip", "1"]) == 0
    url = f"{s3_bucket}/toy"
    upload_tree(ds, url)
    for src in (f"{url}/{shards[0].path}", url):
        out = tmp_path / "remote.png"
        assert main([src, "--out", str(out), "--clip", "1"]) == 0
        np.testing.assert_array_equal(read_png(out), read_png(local))
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main([f"{url}/nothing", "--out", str(tmp_path / "x.png")])
    assert e.value.code == 2 and f"{url}/nothing: no such file or directory" in capsys.readouterr().err


def test_dataset_without_optional_fields(tmp_path, capsys):
    cov = Coverage.of(rgb="dense", intrinsics="dense", pose="dense")
    shard, _ = write_shard(
        tmp_path, [[frame(t, full=False) for t in range(2)]], fields=("frame.json", "rgb.jpg", "mask.png"), coverage=cov
    )
    out = tmp_path / "sheet.png"
    assert main([str(shard), "--out", str(out), "--tile-width", "64"]) == 0
    img = read_png(out)
    _, lay = render_sheet(load_clip(shard, 0)[0], tile_width=64)
    assert (lay.frames, lay.tile_h, lay.tile_w) == ((0, 1), H * 2, W * 2) and img.shape[:2] == lay.size
    assert_text_inside(lay, img.shape)
    assert {"no depth", "no inst", "no doppler"} <= {t.text for t in lay.texts}
    for col in ("depth", "inst", "flow", "doppler"):
        t = lay.tile(img, 0, col)
        assert np.mean(np.all(t == 34, axis=-1)) > 0.5, col  # labelled blank tile
    # --glb has nothing to export: the sheet is still written, the exit is non-zero with a message
    with pytest.raises(SystemExit) as e:
        main([str(shard), "--out", str(out), "--glb", str(tmp_path / "c.glb")])
    assert e.value.code == 2 and "nothing to export" in capsys.readouterr().err
    assert not (tmp_path / "c.glb").exists()


def test_errors_exit_nonzero_naming_the_path(toy, tmp_path, capsys):
    _, shard, _, _ = toy
    out = str(tmp_path / "s.png")
    empty = tmp_path / "empty.tar"
    tarfile.open(empty, "w").close()
    junk = tmp_path / "junk.tar"
    junk.write_bytes(b"not a tar at all" * 10)
    (tmp_path / "folder").mkdir()
    cases = [
        ([str(tmp_path / "missing.tar")], "no such file", "missing.tar"),
        ([str(empty)], "empty shard", "empty.tar"),
        ([str(junk)], "not a readable tar", "junk.tar"),
        ([str(tmp_path / "folder")], "no index.json", "folder"),
        ([str(shard), "--clip", "2"], "out of range", shard.name),
        ([str(shard), "--pair", "0", "3"], "out of range", shard.name),
    ]
    for argv, msg, name in cases:  # bad input: one line in argparse's style, exit status 2
        with pytest.raises(SystemExit) as e:
            main(argv + ["--out", out])
        err = capsys.readouterr().err.splitlines()
        assert e.value.code == 2 and len(err) == 1 and err[0].startswith("python -m datagen.inspect: error: "), err
        assert msg in err[0] and name in err[0], err
    assert not Path(out).exists()
    for argv, msg in (
        ([str(shard)], "nothing to write"),
        ([str(shard), "--video", "t.avi"], ".mp4"),
        ([str(shard), "--video", "t.mp4", "--fps", "0"], "--fps"),
    ):
        with pytest.raises(SystemExit) as e:
            main(argv)
        err = capsys.readouterr().err.splitlines()
        assert e.value.code == 2 and err[-1].startswith("python -m datagen.inspect: error: ") and msg in err[-1]
    r = subprocess.run(
        [sys.executable, "-m", "datagen.inspect", str(tmp_path / "missing.tar"), "--out", out],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and r.stderr.splitlines() == [
        f"python -m datagen.inspect: error: {tmp_path / 'missing.tar'}: no such file or directory"
    ], r.stderr


def test_track_video_decodes_with_tracks_drawn(toy, tmp_path):
    """--video: one MP4 frame per clip frame, the frame upscaled and padded to 16 px, the visible tracks'
    dots in their colours at their pixels, the image elsewhere (decoded with imageio-ffmpeg)."""
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    _, shard, _, frames = toy
    out = tmp_path / "t.mp4"
    assert main([str(shard), "--video", str(out)]) == 0
    k = -(-640 // W)  # the smallest integer upscale to >= 640 px: 20, 480 x 640, already multiples of 16
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert meta["size"] == (W * k, H * k) and meta["fps"] == pytest.approx(10.0)  # timestamps 0.1 s apart
    decoded = [np.frombuffer(f, np.uint8).reshape(H * k, W * k, 3) for f in reader]
    assert len(decoded) == T
    for t, img in enumerate(decoded):
        rgb = np.repeat(np.repeat(frames[t].rgb, k, 0), k, 1).astype(int)
        far = np.ones((H * k, W * k), bool)
        for n in range(len(TRACK_UV)):
            u, v = (TRACK_UV[n] + 0.5) * k - 0.5
            if TRACK_VIS[n]:
                got = img[int(round(v)) - 1 : int(round(v)) + 2, int(round(u)) - 1 : int(round(u)) + 2].reshape(-1, 3)
                assert np.abs(np.median(got, 0) - C.id_color(np.array([n]))[0]).max() < 40, (t, n)
                far[max(0, int(v) - 3 * k) : int(v) + 3 * k, max(0, int(u) - 3 * k) : int(u) + 3 * k] = False
        # 20 px blocks of one colour survive H.264 at high quality: the image is there, not a blank frame
        assert np.median(np.abs(img.astype(int) - rgb)[far]) < 12, t


@pytest.fixture(scope="module")
def legend_sheet(toy, tmp_path_factory):
    """The toy clip with a sky row (bit 4) and an image-invalid row (bit 8) added, and its sheet."""
    frames = []
    for t in range(T):
        f = frame(t)
        m = f.mask.copy()
        m[2] |= 4  # row 0 keeps its depthless pixels with no bit ("none")
        m[3] |= 8
        frames.append(FrameSample(**{**f.__dict__, "mask": m}))
    shard, _ = write_shard(tmp_path_factory.mktemp("legend"), [frames])
    sheet, lay = render_sheet(load_clip(shard, 0)[0], (0, T - 1))
    return sheet, lay, frames


def _swatch(sheet, lay, name):
    """The 10 x 10 swatch drawn left of legend entry ``name`` in the header (draw_legend: 20 px before it)."""
    box = next(t for t in lay.texts if t.text == name and t.y1 <= lay.header_h)
    y = box.y1 - cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)[1]  # the baseline: the box ends below it
    return sheet[y - 8 : y - 1, box.x0 - 12 : box.x0 - 6]  # inside the swatch's outline


MASK_BITS = {"valid": 1, "dynamic": 2, "sky": 4, "image invalid": 8}


@pytest.mark.parametrize(
    "entry",
    [
        "valid",
        "sky",
        "dynamic",
        "image invalid",
        "none",
        "v_r < 0: approaching",
        "v_r = 0",
        "v_r > 0: receding",
        "no value (depth invalid, no flow, v_r unknown)",
        "static world (inst 0)",
    ],
)
def test_each_legend_entry_matches_what_is_drawn(legend_sheet, entry):
    """Every entry of the header's legends: its swatch, and the tiles' pixels where the known input says that
    entry applies, have the same look (mask colours by bit, priority dynamic > sky > valid as drawn; Doppler
    sign: negative = approaching, blue; the hatch of no value; the static world's grey)."""
    sheet, lay, frames = legend_sheet
    sw = _swatch(sheet, lay, entry)
    f0 = frames[0]
    if entry in MASK_BITS or entry == "none":
        colour = np.unique(sw.reshape(-1, 3), axis=0)
        assert len(colour) == 1, entry
        tile = per_pixel(lay.tile(sheet, 0, "mask"))
        bit = MASK_BITS.get(entry, 0)
        if entry == "none":
            where = f0.mask == 0
        else:  # the pixels whose highest-priority bit is this one (MASK_LEGEND: valid < sky < dynamic < invalid)
            order = [1, 4, 2, 8]
            higher = sum(b for b in order[order.index(bit) + 1 :])
            where = ((f0.mask & bit) > 0) & ((f0.mask & higher) == 0)
        assert where.any(), entry
        assert np.all(tile[where] == colour[0]), entry
    elif entry.startswith("v_r"):
        r, g, b = (int(c) for c in sw[4, 4])
        tile = centres(lay.tile(sheet, 0, "doppler")).astype(int)
        v = f0.doppler
        if entry == "v_r = 0":
            assert min(r, g, b) > 220  # white
            return
        sign = -1 if "approaching" in entry else 1
        assert (b - r) * sign < -100  # approaching: blue; receding: red
        strong = np.isfinite(v) & (sign * v > 0.3)
        assert strong.any() and np.all((tile[strong][:, 2] - tile[strong][:, 0]) * sign < 0), entry
    elif entry.startswith("no value"):
        assert C.is_hatch(sw).all() and len(np.unique(sw.reshape(-1, 3), axis=0)) == 2
        for col, none in (("depth", ~(f0.depth_z > 0)), ("doppler", ~np.isfinite(f0.doppler))):
            assert none.any() and C.is_hatch(centres(lay.tile(sheet, 0, col))[none]).all(), col
    else:
        assert np.all(sw == C.STATIC_ID)
        assert np.all(per_pixel(lay.tile(sheet, 0, "inst"))[f0.inst == 0] == C.STATIC_ID)


def test_sheet_counts_the_objects_drawn_and_says_the_doppler_sign(legend_sheet):
    sheet, lay, frames = legend_sheet
    texts = [t.text for t in lay.texts]
    for r in range(T):  # two objects in every frame: ids 7 and 9
        assert f"f{r} inst: 2 objects" in texts
    assert not any("+-" in t for t in texts)
    vmax = np.percentile(np.abs(np.concatenate([f.doppler[np.isfinite(f.doppler)] for f in frames])), 98)
    assert f"f0 v_r -{vmax:.3g} to {vmax:.3g}" in texts  # the toy declares no units
