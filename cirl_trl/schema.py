"""How a config key is declared: once, in a schema dataclass, with its default, its type and
the values it allows.

A schema's fields are the keys this project owns (torchrl's own config nodes keep their own
schemas). ``defaults`` turns a schema into the plain node that Hydra composes (``config``
stores one per group as ``cirl/<name>``; the YAML files pull them in by their defaults lists
and add only torchrl's nodes and other options' values), and ``check_values`` checks a
composed config against the schema, so a mistyped override fails in a second with the key,
the value and what is allowed.

It lives below every stage, beside ``errors``, so each stage's schema can sit with the code
that reads it (the town's in ``envs.town_schema``); it imports nothing of ``cirl_trl`` but
the errors.
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from cirl_trl.errors import ConfigError


@dataclass(frozen=True)
class Allowed:
    """What a key accepts: a test and the words that describe it."""

    test: Callable[[Any], bool]
    text: str


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def at_least(low: float) -> Allowed:
    return Allowed(lambda v: _number(v) and v >= low, f">= {low}")


def above(low: float) -> Allowed:
    return Allowed(lambda v: _number(v) and v > low, f"> {low}")


def within(low: float, high: float, high_open: bool = False) -> Allowed:
    """``[low, high]``, or ``[low, high)`` with ``high_open``."""
    return Allowed(lambda v: _number(v) and low <= v and (v < high if high_open else v <= high),
                   f"in [{low}, {high}{')' if high_open else ']'}")


def between(low: float, high: float) -> Allowed:
    """The open interval ``(low, high)``."""
    return Allowed(lambda v: _number(v) and low < v < high, f"in ({low:g}, {high:g})")


def up_to(high: float) -> Allowed:
    """``(0, high]``: a positive fraction or factor."""
    return Allowed(lambda v: _number(v) and 0 < v <= high, f"in (0, {high:g}]")


def one_of(names: Collection[str]) -> Allowed:
    return Allowed(lambda v: v in names, f"one of {', '.join(names)}")


def each_of(names: Collection[str]) -> Allowed:
    """A non-empty list of ``names``."""
    return Allowed(lambda v: len(v) > 0 and all(n in names for n in v),
                   f"a non-empty list of {', '.join(names)}")


def each(allowed: Allowed) -> Allowed:
    """A non-empty list whose every item is ``allowed``."""
    return Allowed(lambda v: len(v) > 0 and all(allowed.test(x) for x in v),
                   f"a non-empty list of numbers {allowed.text}")


def span(allowed: Allowed) -> Allowed:
    """A ``[min, max]`` pair of numbers ``allowed``, min <= max."""
    return Allowed(lambda v: len(v) == 2 and all(allowed.test(x) for x in v) and v[0] <= v[1],
                   f"a [min, max] pair of numbers {allowed.text} with min <= max")


def optional(allowed: Allowed) -> Allowed:
    return Allowed(lambda v: v is None or allowed.test(v), f"null or {allowed.text}")


def per_dimension(allowed: Allowed) -> Allowed:
    """One number ``allowed`` for every action dimension, or a list of them, one each."""
    return Allowed(lambda v: allowed.test(v) or (isinstance(v, list) and each(allowed).test(v)),
                   f"a number or a list of numbers (one per action dimension), each "
                   f"{allowed.text}")


def _parses(overrides: list) -> bool:
    try:
        OverridesParser.create().parse_overrides([str(o) for o in overrides])
    except HydraException:
        return False
    return True


POSITIVE = at_least(1)
FINITE = Allowed(_number, "finite")
COUNT = at_least(0)
PROBABILITY = within(0.0, 1.0, high_open=True)
OVERRIDES = Allowed(lambda v: isinstance(v, list) and _parses(v),
                    "a list of Hydra overrides (key=value)")
"""A stage's overrides, parsed as Hydra will parse them when the stage starts: a malformed
one fails now, not hours into a pipeline (a key its recipe lacks fails at its stage)."""


def key(default: Any = MISSING, allowed: Allowed | None = None) -> Any:
    """A schema field: its default (``MISSING``: the user must give it) and what it allows."""
    metadata = {"allowed": allowed}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: copy.deepcopy(default), metadata=metadata)
    return field(default=default, metadata=metadata)


def group(schema: type, **changed: Any) -> Any:
    """A nested schema, its defaults but those ``changed`` here (a second use of a schema,
    such as the critic's optimiser beside the actor's)."""
    return field(default_factory=lambda: schema(**copy.deepcopy(changed)),
                 metadata={"schema": schema})


def defaults(schema: type) -> dict[str, Any]:
    """The schema's keys and defaults as a plain node (no types: the checks run when a recipe
    starts, where they fail in one line, not in Hydra's multi-line composition error); a
    fresh copy each call."""
    return copy.deepcopy(_defaults(schema))


@functools.cache
def _defaults(schema: type) -> dict[str, Any]:
    # built once: OmegaConf's structured node took about 20 ms of a town's 50 ms set-up
    return OmegaConf.to_container(OmegaConf.structured(schema))


def _pick(values: Mapping[str, Any], schema: type, prefix: str) -> dict[str, Any]:
    """The keys of ``values`` that ``schema`` knows, nested schemas picked alike; a key the
    schema declares and ``values`` lacks (removed with ``~key``) is an error."""
    picked = {}
    for f in fields(schema):
        if f.name not in values:
            raise ConfigError(f"{prefix}{f.name} is missing")
        value, nested = values[f.name], f.metadata.get("schema")
        if nested is not None and isinstance(value, Mapping):
            value = _pick(value, nested, f"{prefix}{f.name}.")
        picked[f.name] = value
    return picked


def _check_ranges(node: DictConfig, schema: type, prefix: str) -> None:
    for f in fields(schema):
        value, nested = node[f.name], f.metadata.get("schema")
        if nested is not None:
            _check_ranges(value, nested, f"{prefix}{f.name}.")
            continue
        allowed = f.metadata.get("allowed")
        if isinstance(value, (ListConfig, DictConfig)):
            value = OmegaConf.to_container(value)
        if allowed is not None and not allowed.test(value):
            raise ConfigError(f"{prefix}{f.name}={value!r}: must be {allowed.text}")


def check_values(values: Mapping[str, Any] | DictConfig, schema: type, prefix: str) -> None:
    """Check ``values`` against ``schema``: every key present, of its type, allowed;
    ``prefix`` names their place in the recipe's config (``"rl."``). Raises ConfigError on
    the first bad key."""
    if isinstance(values, DictConfig):
        values = OmegaConf.to_container(values, resolve=True)
    try:
        typed = OmegaConf.merge(OmegaConf.structured(schema), _pick(values, schema, prefix))
        missing = sorted(OmegaConf.missing_keys(typed))
        if missing:
            raise ConfigError(f"{prefix}{missing[0]} is missing")
    except OmegaConfBaseException as err:
        value = getattr(err, "value", None)
        reason = str(err.msg).splitlines()[0] if getattr(err, "msg", None) else str(err)
        raise ConfigError(f"{prefix}{err.full_key}={value!r}: {reason}") from None
    _check_ranges(typed, schema, prefix)
