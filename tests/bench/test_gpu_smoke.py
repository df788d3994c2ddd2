"""bench/gpu.py --smoke: every part of the prepared device run executes on the CPU (tiny config) and records
results in results.json / results.md as it goes; a failing part is recorded and the next one still runs."""

from __future__ import annotations

import json
import math

import pytest

from bench import gpu
from model.config import make_config
from model.plan import plan_step


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_gpu")
    assert gpu.main(["--smoke", "--out", str(out)]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_every_part_runs_and_is_written(smoke):
    out, res = smoke
    assert list(res) == list(gpu.PARTS)
    failed = {k: v.get("error") for k, v in res.items() if v["status"] != "ok"}
    assert not failed
    md = (out / "results.md").read_text()
    assert all(f"## {name}" in md for name in gpu.PARTS) and "| goal | measured | target |" in md


def test_measurements_are_sane(smoke):
    _, res = smoke
    inf, tr = res["inference"], res["train_step"]
    assert inf["frames"] == 2 and inf["seconds"] > 0 and len(inf["seconds_all"]) == 5
    for key in ("ckpt_off", "ckpt_on"):
        rec = tr[key]
        assert rec["losses_finite"] and rec["step_s"] > 0 and rec["tokens_per_s"] > 0
        # FLOPs counted by FlopCounterMode vs the plan at the same size (independent count, within 25 %)
        assert rec["counted_flops"] == pytest.approx(rec["plan_hardware_flops_at_counted"], rel=0.25)
    det = res["determinism"]
    assert det["deterministic_off"]["weights_bitwise_equal"]  # on the CPU even without the switch
    tf = res["targets_tf32"]["tf32_on"]["max_rel_diff_vs_cpu"]
    assert tf and all(v < 1e-5 for v in tf.values())  # expanded on the CPU: equal to the CPU reference
    assert res["bf16_error"]["rel_rms"] < 0.05 and res["sync_debug"]["skipped"].startswith("CUDA only")
    assert {"exact", "phone_mono"} <= set(res["expand"])
    assert res["checkpoint"]["gib"] > 0
    la = res["launch"]
    assert la["checkpoints_after_first"] and la["resumed"] and la["resumed_rc"] == 0
    assert la["last_step"] == 2 and la["losses_finite"] and math.isfinite(la["data_wait_mean"])


def test_a_failing_part_is_recorded_and_the_rest_runs(tmp_path):
    run = gpu.Run(tmp_path, gpu.setting(smoke=True))
    run.part("broken", lambda r: 1 / 0)
    run.part("env", gpu.part_env)
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["broken"]["status"] == "failed" and "ZeroDivisionError" in res["broken"]["error"]
    assert res["env"]["status"] == "ok" and res["env"]["config"] == "tiny"


def test_plan_flag_prints_the_table(capsys):
    assert (
        gpu.main(
            [
                "--plan",
                "--config",
                "tiny",
                "--views",
                "6",
                "--views-per-sample",
                "3",
                "--res",
                "112",
                "84",
                "--no-grad-ckpt",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    expected = plan_step(make_config("tiny"), 6, 3, 112, 84, "bf16", False)
    assert f"| parameters | {expected.parameters:,} |" in text and "checkpointing off" in text
