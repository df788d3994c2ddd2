"""cfg: typed dataclasses from plain data, shared validators, overrides, YAML presets with extends.

Every expected value is written out by hand here; the dataclasses are small local ones made for the claims."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Mapping, Optional

import pytest

import cfg
from cfg import validate


@dataclass(frozen=True)
class Leaf:
    rate: float = 0.5
    name: str = "a"

    def __post_init__(self):
        validate.probability(self.rate, "leaf.rate")


@dataclass(frozen=True)
class Mid:
    leaf: Leaf = field(default_factory=Leaf)
    leaves: tuple[Leaf, ...] = ()
    opt: Optional[Leaf] = None
    pair: tuple[int, float] = (1, 2.0)
    tags: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Root:
    mid: Mid = field(default_factory=Mid)
    mode: Literal["fast", "exact"] = "fast"
    size: int = 3
    scale: float | None = None
    weights: Mapping[str, float] = field(default_factory=dict)


PRESETS = {Leaf: {"slow": Leaf(rate=0.1, name="slow")}}


def test_nested_types_are_built():
    r = cfg.from_dict(
        Root,
        {
            "mid": {
                "leaf": {"rate": 1},
                "leaves": [{"name": "x"}, {"rate": 0.25}],
                "opt": {"name": "o"},
                "pair": [4, 5],
                "tags": ["p", "q"],
            },
            "mode": "exact",
            "scale": 2,
            "weights": {"a": 1},
        },
    )
    assert r == Root(
        mid=Mid(
            leaf=Leaf(rate=1.0),
            leaves=(Leaf(name="x"), Leaf(rate=0.25)),
            opt=Leaf(name="o"),
            pair=(4, 5.0),
            tags=["p", "q"],
        ),
        mode="exact",
        scale=2.0,
        weights={"a": 1.0},
    )
    assert isinstance(r.mid.leaf.rate, float) and isinstance(r.mid.pair[1], float) and isinstance(r.scale, float)
    assert cfg.from_dict(Root, {}) == Root()
    assert cfg.from_dict(Root, {"scale": None, "mid": {"opt": None}}) == Root()


def test_unknown_keys_name_the_full_dotted_path():
    with pytest.raises(
        cfg.UnknownKeyError,
        match=r"^config\.mid\.leaves\[1\]: unknown key\(s\) \['rte'\]; known: "
        r"\['name', 'rate'\]$",
    ) as e:
        cfg.from_dict(Root, {"mid": {"leaves": [{}, {"rte": 1}]}})
    assert (e.value.path, e.value.unknown, e.value.known) == ("config.mid.leaves[1]", ["rte"], ["name", "rate"])
    with pytest.raises(ValueError, match=r"^run\.mid: unknown key\(s\) \['b', 'z'\]"):
        cfg.from_dict(Root, {"mid": {"z": 1, "b": 2}}, "run")


@pytest.mark.parametrize(
    "data, match",
    [
        ({"size": "3"}, r"config\.size: expected int, got '3'"),
        ({"size": True}, r"config\.size: expected int, got True"),
        ({"scale": "big"}, r"config\.scale: expected float"),
        ({"mid": {"pair": [1]}}, r"config\.mid\.pair: expected 2 items, got 1"),
        ({"mid": {"tags": "p"}}, r"config\.mid\.tags: expected a list"),
        ({"mid": 3}, r"config\.mid: expected a mapping"),
        ({"mode": "slow"}, r"config\.mode: must be one of \['fast', 'exact'\], got 'slow'"),
    ],
)
def test_wrong_types_are_rejected_with_their_path(data, match):
    with pytest.raises((TypeError, ValueError), match=match):
        cfg.from_dict(Root, data)


def test_validators_run_and_name_the_field():
    with pytest.raises(ValueError, match=r"leaf\.rate: must be a probability in \[0, 1\], got 2"):
        cfg.from_dict(Root, {"mid": {"leaf": {"rate": 2}}})


def test_presets_by_name_and_with_replaced_fields():
    r = cfg.from_dict(Mid, {"leaf": "slow", "opt": {"preset": "slow", "rate": 0.2}}, presets=PRESETS)
    assert r.leaf == Leaf(rate=0.1, name="slow") and r.opt == Leaf(rate=0.2, name="slow")
    with pytest.raises(ValueError, match=r"config\.leaf: unknown preset 'fast'; known: \['slow'\]"):
        cfg.from_dict(Mid, {"leaf": "fast"}, presets=PRESETS)
    with pytest.raises(ValueError, match=r"config\.opt\.preset: unknown preset 'x'"):
        cfg.from_dict(Mid, {"opt": {"preset": "x"}}, presets=PRESETS)
    with pytest.raises(ValueError, match=r"config\.opt: unknown key\(s\) \['rat'\]"):
        cfg.from_dict(Mid, {"opt": {"preset": "slow", "rat": 0.2}}, presets=PRESETS)
    with pytest.raises(TypeError, match="expected a mapping"):  # no preset table: a name is no mapping
        cfg.from_dict(Mid, {"leaf": "slow"})


def test_replace_keeps_what_is_not_given_and_non_strict_leaves_scalars_to_post_init():
    base = Root(mid=Mid(leaf=Leaf(rate=0.3, name="k")), size=7)
    r = cfg.replace(base, {"mid": {"leaf": {"name": "n"}, "pair": [2, 3]}})
    assert r == Root(mid=Mid(leaf=Leaf(rate=0.3, name="n"), pair=(2, 3.0)), size=7)
    assert base.mid.leaf.name == "k"
    with pytest.raises(cfg.UnknownKeyError, match=r"^mid\.leaf: unknown key"):
        cfg.replace(base, {"mid": {"leaf": {"nme": 1}}})
    loose = cfg.replace(base, {"size": "7", "mid": {"pair": [1, 2, 3]}}, strict=False)
    assert loose.size == "7" and loose.mid.pair == (1, 2, 3)


def test_shared_validators():
    validate.integer(2, "a.b", 2)
    for bad in (1, 2.0, True):
        with pytest.raises(ValueError, match=r"^a\.b: must be an int >= 2, got "):
            validate.integer(bad, "a.b", 2)
    validate.number(0.0, "n")
    with pytest.raises(ValueError, match=r"^n: must be a number > 0.0, got 0"):
        validate.number(0, "n", lo_open=True)
    with pytest.raises(ValueError, match=r"must be a number >= 0.0 and <= 1.0, got inf"):
        validate.number(float("inf"), "n", 0.0, 1.0)
    validate.optional_number(None, "n")
    with pytest.raises(ValueError, match=r"^r: must be \(min, max\) with 0 <= min <= max <= 1, got \(0.5, 0.2\)"):
        validate.interval((0.5, 0.2), "r", 0, 1)
    with pytest.raises(ValueError, match=r"^c: 'x' not in \('a', 'b'\)"):
        validate.choice("x", "c", ("a", "b"))
    with pytest.raises(ValueError, match=r"^f: must be a bool, got 1"):
        validate.boolean(1, "f")
    assert validate.is_number(3) and not validate.is_number(float("nan")) and not validate.is_int(False)


def test_overrides_parse_as_json_else_string_and_merge_nested():
    got = cfg.parse_overrides(["a.b.c=3", "a.b.d=true", "a.e=[1, 2]", "f=hello", "g=null", "a.b.c=1e-5", "h="])
    assert got == {"a": {"b": {"c": 1e-5, "d": True}, "e": [1, 2]}, "f": "hello", "g": None, "h": ""}
    for bad in ("a", "=1", "a..b=1"):
        with pytest.raises(ValueError, match="KEY=VALUE"):
            cfg.parse_overrides([bad])
    with pytest.raises(ValueError, match="conflicts with an earlier value of 'a'"):
        cfg.parse_overrides(["a=1", "a.b=2"])
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 4}
    assert cfg.merge_nested(base, {"a": {"c": [3]}, "e": {"f": 5}}) == {"a": {"b": 1, "c": [3]}, "d": 4, "e": {"f": 5}}
    assert base == {"a": {"b": 1, "c": [1, 2]}, "d": 4}


def test_yaml_presets_extend_by_name_and_path_and_cycles_fail(tmp_path):
    (tmp_path / "base.yaml").write_text("a: {b: 1, c: 2}\nlist: [1, 2]\n")
    (tmp_path / "child.yaml").write_text("extends: base\na: {c: 3}\nlist: [9]\n")
    (tmp_path / "grand.yaml").write_text(f"extends: {tmp_path / 'child.yaml'}\nz: 0\n")
    reg = {n: tmp_path / f"{n}.yaml" for n in ("base", "child", "loop1", "loop2")}
    assert cfg.load_preset("child", reg) == {"a": {"b": 1, "c": 3}, "list": [9]}
    assert cfg.load_preset(tmp_path / "grand.yaml", reg) == {"a": {"b": 1, "c": 3}, "list": [9], "z": 0}
    (tmp_path / "loop1.yaml").write_text("extends: loop2\n")
    (tmp_path / "loop2.yaml").write_text("extends: loop1\n")
    with pytest.raises(ValueError, match="'extends' cycle"):
        cfg.load_preset("loop1", reg)
    with pytest.raises(ValueError, match=r"unknown thing 'nope': not one of \['base'"):
        cfg.load_preset("nope", reg, "thing")
    (tmp_path / "list.yaml").write_text("[1]\n")
    with pytest.raises(ValueError, match="must be a mapping"):
        cfg.load_preset(tmp_path / "list.yaml", reg)
