"""A CPU tensor standing for a device tensor: any read of its value on the host raises.

On CUDA each of these reads is a device synchronisation (the host waits for the queued kernels), and a
data-dependent shape (``nonzero``, boolean indexing, ``unique``, ``masked_select``) is one too. Wrapping
the tensors that would live on the device (``x.as_subclass(HostReadTrap)``) finds every such read on the CPU:
the subclass propagates through torch operations by ``__torch_function__``. ``HostReadTrap.disarmed()``
allows reads (where the code under test reads on purpose, e.g. once per ``log_every`` steps)."""

from __future__ import annotations

import contextlib

import torch

#: Tensor functions and methods whose result needs the value on the host.
HOST_READS = frozenset(
    {
        "__bool__",
        "__float__",
        "__int__",
        "__index__",
        "__complex__",
        "item",
        "tolist",
        "numpy",
        "nonzero",
        "argwhere",
        "unique",
        "unique_consecutive",
        "_unique2",
        "masked_select",
        "repeat_interleave",
    }
)


class HostRead(AssertionError):
    """A device value read on the host (a synchronisation) where none is allowed."""


class HostReadTrap(torch.Tensor):
    armed = True

    @classmethod
    def __torch_function__(cls, func, types, args=(), kwargs=None):
        if cls.armed:
            name = getattr(func, "__name__", "")
            if name in HOST_READS:
                raise HostRead(f"host read of a device value: {name}")
            if name in ("__getitem__", "__setitem__"):
                idx = args[1] if isinstance(args[1], tuple) else (args[1],)
                if any(torch.is_tensor(i) and i.dtype == torch.bool for i in idx):
                    raise HostRead(f"boolean-mask indexing (a data-dependent shape): {name}")
        return super().__torch_function__(func, types, args, kwargs or {})

    @classmethod
    @contextlib.contextmanager
    def disarmed(cls):
        cls.armed = False
        try:
            yield
        finally:
            cls.armed = True


def trap(t: torch.Tensor) -> torch.Tensor:
    return t.as_subclass(HostReadTrap)


class TrappingTorch:
    """Stands in for the ``torch`` module of the module under test (``monkeypatch.setattr(mod, "torch", ...)``):
    its tensor factories return traps, so planes allocated on the device are traps like the copied data."""

    FACTORIES = frozenset(
        {"zeros", "ones", "empty", "full", "arange", "tensor", "zeros_like", "ones_like", "empty_like", "full_like"}
    )

    def __getattr__(self, name):
        f = getattr(torch, name)
        if name in self.FACTORIES:
            return lambda *a, **k: trap(f(*a, **k))
        return f
