"""The loader's CUDA data path, checked on the CPU: the DataLoader's flags per device, and the side-stream
prefetch (every batch expanded inside the side stream, the consumer waiting on it and recording each tensor
before the batch is handed over), whose batches equal the CPU path's."""

from __future__ import annotations

import contextlib

import torch
from loader_testlib import batch_digest, small_config

from loaders import build_loader
from loaders.pipeline import prefetch_expand


def test_dataloader_flags_follow_the_device(data_root):
    cfg = small_config(data_root, num_workers=2, prefetch_factor=3)
    for device, pinned in ((None, False), ("cpu", False), ("cuda", True), (torch.device("cuda", 1), True)):
        dl = build_loader(cfg, device=device).dataloader()
        assert dl.pin_memory is pinned, device
        assert dl.persistent_workers is False and dl.prefetch_factor == 3 and dl.num_workers == 2
    assert build_loader(small_config(data_root)).dataloader().prefetch_factor is None  # no workers


class _Log:
    """Fake streams: everything they are asked, in order, in one list."""

    def __init__(self):
        self.calls, self.inside = [], False

    def stream(self, name):
        log = self

        class S:
            def wait_stream(self, other):
                log.calls.append(("wait", name, other.name))

        s = S()
        s.name = name
        return s

    @contextlib.contextmanager
    def on(self, stream):
        self.calls.append(("enter", stream.name))
        self.inside = True
        yield
        self.inside = False
        self.calls.append(("exit", stream.name))


def test_prefetch_expands_on_the_side_stream_and_hands_over_after_a_wait(data_root, monkeypatch):
    from loaders import pipeline

    log = _Log()
    side, consumer = log.stream("side"), log.stream("default")
    real = pipeline.expand_batch

    def expand(b, device, non_blocking):
        assert log.inside and non_blocking, "expanded inside the side stream"
        log.calls.append(("expand",))
        return real(b, device, non_blocking=non_blocking)

    monkeypatch.setattr(pipeline, "expand_batch", expand)
    loader = build_loader(small_config(data_root, batches_per_epoch=2), packed=True)
    packed = [dict(b) for b in loader]
    recorded = []
    out = list(
        prefetch_expand(
            iter(packed),
            torch.device("cpu"),
            (side, log.on, consumer, lambda t, s: recorded.append((t.data_ptr(), s.name))),
        )
    )
    n_tensors = [sum(torch.is_tensor(v) for v in o.values()) for o in out]
    per_batch = ["enter", "expand", "exit", "wait"]
    assert [c[0] for c in log.calls] == per_batch * 2
    assert ("wait", "default", "side") in log.calls
    assert len(recorded) == sum(n_tensors) and {s for _, s in recorded} == {"default"}
    monkeypatch.undo()
    want = [real(b, None) for b in packed]  # the CPU path's expansion of the same packed batches
    digests = [batch_digest({k: v for k, v in o.items() if torch.is_tensor(v)}) for o in out + want]
    assert digests[:2] == digests[2:] and len(set(digests)) == 2
