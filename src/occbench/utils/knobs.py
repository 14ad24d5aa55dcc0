"""The constructor's signature is each stage's and datamodule's config schema: every key of a ``model`` or
``data`` node is checked against the annotation of the parameter of that name when the config is composed,
so ``model.theta_a=abc`` or ``model.feature_sup=resnt`` is refused in one line before anything runs.

Hand-written because OmegaConf 2.3's structured configs take neither ``Literal`` nor unions of
primitives, which is how the options of a knob are written (``Literal["sum", "mean"]``); an ``Enum`` schema
would put enum objects into hyperparameters and checkpoints. The signature keeps the types, the options and
the defaults of a Python-built stage in one place.
"""

from __future__ import annotations

import collections.abc
import inspect
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal

from omegaconf import DictConfig, ListConfig, OmegaConf

from occbench.errors import ConfigError

SCHEMA_GROUPS = ("model", "data")
_SEQUENCES = (list, tuple, collections.abc.Sequence)
_MAPPINGS = (dict, collections.abc.Mapping)


def parameters(cls: type) -> tuple[dict[str, Any], bool]:
    """Annotated parameters of ``cls``'s constructor, following ``**kwargs`` into the base classes, and
    whether the chain still ends in ``**kwargs`` (then unknown keys cannot be refused)."""
    hints: dict[str, Any] = {}
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        resolved = typing.get_type_hints(init)
        signature = inspect.signature(init)
        for name, param in signature.parameters.items():
            if name != "self" and param.kind not in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
                hints.setdefault(name, resolved.get(name, Any))
        if not any(p.kind == p.VAR_KEYWORD for p in signature.parameters.values()):
            return hints, False
    return hints, True


def matches(value: Any, hint: Any) -> bool:
    """Whether a config value (plain or OmegaConf container) fits the type ``hint``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any or hint is inspect.Parameter.empty:
        return True
    if origin is Literal:
        return any(value == a and type(value) is type(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return any(matches(value, a) for a in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if hint in _SEQUENCES or origin in _SEQUENCES:
        if isinstance(value, str) or not isinstance(value, list | tuple | ListConfig):
            return False
        item = args[0] if args and (len(args) == 1 or args[-1] is Ellipsis) else Any
        return all(matches(v, item) for v in value)
    if hint in _MAPPINGS or origin in _MAPPINGS:
        return isinstance(value, dict | DictConfig | Mapping)
    return True  # a class the config cannot express (e.g. DatasetInfo): passed in code, not checked


def describe(hint: Any) -> str:
    """``hint`` in words for an error message."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(describe(a) for a in args)
    if hint is type(None):
        return "null"
    if hint is bool:
        return "true or false"
    if hint in (int, float, str):
        return {int: "an integer", float: "a number", str: "a string"}[hint]
    if hint in _SEQUENCES or origin in _SEQUENCES:
        item = args[0] if args and (len(args) == 1 or args[-1] is Ellipsis) else None
        return f"a list of ({describe(item)})" if item is not None else "a list"
    if hint in _MAPPINGS or origin in _MAPPINGS:
        return "a mapping"
    return getattr(hint, "__name__", str(hint))


def check_arguments(cls: type, values: Mapping[str, Any], prefix: str) -> None:
    """Refuse, naming ``<prefix>.<key>``, a key ``cls`` does not take or a value its annotation excludes.

    Raises:
        ConfigError: one line, e.g. ``model.theta_a='abc': expected a number (VisFrontierStage)``.
    """
    hints, open_ended = parameters(cls)
    for key, value in values.items():
        if key.startswith("_") or value == "???":
            continue
        if key not in hints:
            if open_ended:
                continue
            raise ConfigError(f"{prefix}.{key}: not a setting of {cls.__name__} (known: {', '.join(sorted(hints))})")
        if not matches(value, hints[key]):
            raise ConfigError(f"{prefix}.{key}={value!r}: expected {describe(hints[key])} ({cls.__name__})")


def check_own_arguments(cls: type, frame_locals: Mapping[str, Any], prefix: str = "model") -> None:
    """:func:`check_arguments` for the parameters ``cls.__init__`` itself declares, from its ``locals()``: a
    stage built in Python is checked as a composed config is (each class of a chain checks its own)."""
    own = {name for name, p in inspect.signature(cls.__init__).parameters.items()
           if name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
    check_arguments(cls, {k: v for k, v in frame_locals.items() if k in own}, prefix)


def check_knobs(cfg: DictConfig, source: str) -> None:
    """:func:`check_arguments` for the ``model`` and ``data`` nodes of a composed training config; ``source``
    (a file, or an ablation row) prefixes the message. Run after :func:`~occbench.utils.config.check_targets`,
    which allows the classes imported here."""
    from hydra.utils import get_class

    for group in SCHEMA_GROUPS:
        node = cfg.get(group)
        if not isinstance(node, DictConfig) or "_target_" not in node:
            continue
        values = OmegaConf.to_container(node, resolve=True, throw_on_missing=False)
        try:
            check_arguments(get_class(node._target_), values, group)
        except ConfigError as error:
            raise ConfigError(f"{source}: {error}") from None
