"""Write a few batches to disk for inspection: ``OUT/batch_%04d.npz`` and ``OUT/batch_%04d.png``.

    python -m loaders.preview --data DIR [--mixture PRESET] --batches N --seed S --out OUT [--sensors SUITE]

DIR is the data root the preset's dataset paths are relative to; a DIR holding index.json is used as
the single dataset of the run (the preset's other settings kept). Each npz holds exactly the batch
contract's tensors plus ``dataset`` (B,) and ``key`` (B, V) as fixed-width unicode arrays (no
pickles); the zip is written with a fixed date so the same seed gives byte-identical files. The PNG
sheet has a header band naming the columns and the mask colours, then one row per view: image, depth
along the ray, scene-flow magnitude on the reference grid, masks (R valid, G flow valid, B dynamic;
overlaps add, e.g. valid + flow valid = yellow) and the modalities given (upper case) or dropped
(lower). Drawn with numpy and OpenCV, with the text and legend helpers of ``datagen.inspect``'s sheet.

With simulated sensors (a dataset entry's ``sensors``, or ``--sensors SUITE`` for every dataset) the
npz also holds the exact inputs (``exact_cond_*``, ``loaders.expand.expand_batch(exact_inputs=True)``) and the
sheet gains four columns: the depth input exact and simulated, the radial velocity input exact and
simulated (sparse returns are single pixels), and the label column gives each view's simulated pose error
(translation m, rotation deg) and ray-direction error (max deg).
"""

from __future__ import annotations

import argparse
import io
import zipfile
from pathlib import Path

import cv2
import numpy as np

from datagen.inspect.sheet import BG, DIM, LINE_H, draw_legend, put_text

from .config import MODALITIES
from .mixture import load_mixture, preset_dict

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def batch_arrays(batch: dict) -> dict[str, np.ndarray]:
    """Tensors as numpy plus the string keys as fixed-width unicode arrays."""
    out = {k: v.numpy() for k, v in batch.items() if k not in ("dataset", "key")}
    out["dataset"] = np.array(batch["dataset"], dtype=str)
    out["key"] = np.array(batch["key"], dtype=str)
    return out


def save_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    """Deterministic, pickle-free npz (members in sorted order, fixed timestamps, deflated)."""
    with zipfile.ZipFile(path, "w") as zf:
        for k in sorted(arrays):
            a = np.asarray(arrays[k])
            if a.dtype == object:
                raise ValueError(f"{k}: object arrays are not written (no pickles)")
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(a), allow_pickle=False)
            info = zipfile.ZipInfo(f"{k}.npy", date_time=_ZIP_DATE)
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, buf.getvalue(), compresslevel=6)


def _colorize(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    v = x[valid]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
    u8 = np.clip((x - lo) / max(hi - lo, 1e-9) * 255, 0, 255).astype(np.uint8)
    rgb = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)[..., ::-1]
    rgb[~valid] = 0
    return rgb


#: Column headers of the sheet, left to right (the last is the modality label column).
COLUMN_HEADERS = ("image", "depth along ray", "|flow| ref grid", "masks", "GIVEN / dropped")
#: Extra columns (before the label column) when the batch has simulated sensors.
SENSOR_HEADERS = ("depth in: exact", "depth in: sensor", "v_r in: exact", "v_r in: sensor")
#: The masks tile's channels: (name, RGB colour); overlapping bits add their colours.
MASK_COLOURS = (("valid", (255, 0, 0)), ("flow valid (ref grid)", (0, 255, 0)), ("dynamic", (0, 0, 255)))
#: Height of the header band (column headers, then the mask legend).
HEADER_H = 2 * LINE_H + 6
TEXT_W = 7 * 14  # the modality label column


def _header(width: int, tile_w: int, headers: tuple[str, ...] = COLUMN_HEADERS) -> np.ndarray:
    """The header band: column headers over each column, then the mask legend and colour notes."""
    band = np.full((HEADER_H, width, 3), BG, np.uint8)
    n = len(headers)
    for c, name in enumerate(headers):
        w = tile_w if c < n - 1 else TEXT_W
        put_text(band, name, c * tile_w + 2, LINE_H - 4, width=w - 4)
    y = 2 * LINE_H - 2
    x = draw_legend(band, 4, y, MASK_COLOURS, "masks:")
    if width - x - 12 > 20:
        put_text(band, "| overlaps add (valid + flow = yellow) | depth, |flow|: TURBO, invalid black",
                 x + 8, y, DIM, width - x - 12)
    return band


def _radial(doppler: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """(H, W) signed radial velocity of a cond_doppler tile (3, H, W) along the unit rays (3, H, W)."""
    return (doppler * rays).sum(0)


def _sensor_tiles(a: dict[str, np.ndarray], b: int, v: int) -> list[np.ndarray]:
    """Exact and simulated depth and radial-velocity inputs of one view (the same colour range per pair)."""
    tiles = []
    for key in ("cond_depth_along_ray", "cond_doppler"):
        ex, sim = a[f"exact_{key}"][b, v], a[key][b, v]
        if key == "cond_doppler":
            ex, sim = _radial(ex, a["gt_ray_dirs"][b, v]), _radial(sim, a["gt_ray_dirs"][b, v])
            given_ex, given_sim = np.abs(a[f"exact_{key}"][b, v]).sum(0) > 0, np.abs(a[key][b, v]).sum(0) > 0
        else:
            ex, sim = ex[0], sim[0]
            given_ex, given_sim = ex > 0, sim > 0
        both = np.concatenate([ex[given_ex], sim[given_sim]])
        lo, hi = (float(both.min()), float(both.max())) if both.size else (0.0, 1.0)
        for x, g in ((ex, given_ex), (sim, given_sim)):
            u8 = np.clip((x - lo) / max(hi - lo, 1e-9) * 255, 0, 255).astype(np.uint8)
            rgb = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)[..., ::-1].copy()
            rgb[~g] = 0
            tiles.append(rgb)
    return tiles


def _pose_ray_error(a: dict[str, np.ndarray], b: int, v: int) -> tuple[str, str]:
    """Text: the simulated pose error (translation m, rotation deg) and the max ray-direction error (deg)."""
    dt = float(np.linalg.norm(a["cond_cam_trans"][b, v] - a["exact_cond_cam_trans"][b, v]))
    q, q0 = a["cond_cam_quats"][b, v].astype(np.float64), a["exact_cond_cam_quats"][b, v].astype(np.float64)
    dq = 2.0 * np.degrees(np.arccos(np.clip(abs(float(q @ q0)), 0.0, 1.0))) if np.any(q) and np.any(q0) else 0.0
    r, r0 = a["cond_ray_dirs"][b, v], a["exact_cond_ray_dirs"][b, v]
    cos = np.clip((r * r0).sum(0), -1.0, 1.0)
    dr = float(np.degrees(np.arccos(cos)).max()) if np.any(r) and np.any(r0) else 0.0
    return f"dt {dt:.3f} dR {dq:.2f}", f"ray {dr:.2f} deg"


def contact_sheet(a: dict[str, np.ndarray], scale: int = 2) -> np.ndarray:
    """(rows, cols, 3) uint8 RGB sheet of one batch: a header band (:data:`HEADER_H` rows: column
    headers, mask legend), then one row of tiles per sample x view (with the exact and simulated inputs
    when the batch holds ``exact_cond_*``)."""
    B, V, _, H, W = a["images"].shape
    text_w = TEXT_W
    sensors = "exact_cond_depth_along_ray" in a
    headers = COLUMN_HEADERS[:4] + (SENSOR_HEADERS if sensors else ()) + COLUMN_HEADERS[4:]
    rows = []
    for b in range(B):
        for v in range(V):
            img = (a["images"][b, v].transpose(1, 2, 0) * 255 + 0.5).astype(np.uint8)
            depth = _colorize(a["gt_depth_along_ray"][b, v, 0], a["gt_valid"][b, v])
            fv = a["gt_flow_valid"][b, v]
            flow = _colorize(np.linalg.norm(a["gt_scene_flow"][b, v], axis=0), fv)
            masks = np.stack([a["gt_valid"][b, v], fv, a["gt_dynamic"][b, v]], -1).astype(np.uint8) * 255
            tiles = [img, depth, flow, masks] + (_sensor_tiles(a, b, v) if sensors else [])
            tiles = [cv2.resize(t, (W * scale, H * scale), interpolation=cv2.INTER_NEAREST) for t in tiles]
            label = np.zeros((H * scale, text_w, 3), np.uint8)
            for k, m in enumerate(MODALITIES):
                on = bool(a[f"has_{m}"][b, v])
                txt = m[:7].upper() if on else m[:7]
                cv2.putText(label, txt, (2, 10 + 11 * k), cv2.FONT_HERSHEY_PLAIN, 0.7,
                            (80, 255, 80) if on else (110, 110, 110), 1, cv2.LINE_8)
            if sensors:
                for k, txt in enumerate(_pose_ray_error(a, b, v)):
                    cv2.putText(label, txt, (2, 10 + 11 * (len(MODALITIES) + k)), cv2.FONT_HERSHEY_PLAIN, 0.7,
                                (230, 200, 80), 1, cv2.LINE_8)
            rows.append(np.concatenate(tiles + [label], 1))
    n_tiles = len(headers) - 1
    return np.concatenate([_header(n_tiles * W * scale + text_w, W * scale, headers)] + rows, 0)


def main(argv: list[str] | None = None) -> int:
    import dataclasses

    from .expand import expand_batch
    from .pipeline import build_loader
    from .sensors import SUITES

    p = argparse.ArgumentParser(prog="python -m loaders.preview", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True, help="data root (or one converted dataset folder)")
    p.add_argument("--mixture", default="synthetic", help="preset name or YAML path (default: synthetic)")
    p.add_argument("--batches", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--sensors", choices=sorted(SUITES), default=None,
                   help="simulate this sensor suite (loaders.sensors.SUITES) for every dataset")
    args = p.parse_args(argv)
    if args.batches < 1:
        p.error("--batches must be >= 1")
    if not args.data.is_dir():  # bad input: one line, status 2 (not a traceback)
        p.exit(2, f"{p.prog}: error: --data {args.data}: no such directory\n")
    over = {"seed": args.seed, "num_workers": 0, "batches_per_epoch": args.batches}
    try:
        if (args.data / "index.json").exists():  # one dataset folder: it replaces the preset's datasets
            name = preset_dict(args.mixture)["datasets"][0]["name"]
            over["datasets"] = [{"name": name, "path": str(args.data.resolve()), "weight": 1.0}]
            cfg = load_mixture(args.mixture, "", over)
        else:
            cfg = load_mixture(args.mixture, args.data, over)
        if args.sensors is not None:
            cfg = dataclasses.replace(cfg, datasets=tuple(dataclasses.replace(d, sensors=SUITES[args.sensors])
                                                          for d in cfg.datasets))
        loader = build_loader(cfg, packed=True)  # opens every dataset's index: a missing one fails here
    except (OSError, ValueError, KeyError, TypeError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        p.exit(2, f"{p.prog}: error: {msg}\n")
    simulated = any(d.sensors is not None and d.sensors.any() for d in cfg.datasets)
    args.out.mkdir(parents=True, exist_ok=True)
    for i, packed in enumerate(loader):
        batch = expand_batch(packed, exact_inputs=simulated)
        a = batch_arrays(batch)
        save_npz(args.out / f"batch_{i:04d}.npz", a)
        ok, png = cv2.imencode(".png", cv2.cvtColor(contact_sheet(a), cv2.COLOR_RGB2BGR))
        (args.out / f"batch_{i:04d}.png").write_bytes(png.tobytes())
        B, V = a["images"].shape[:2]
        print(f"batch {i}: {B} x {V} views at {a['images'].shape[-1]}x{a['images'].shape[-2]}, datasets {sorted(set(batch['dataset']))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
