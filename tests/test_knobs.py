"""Knob values are checked against the stage's (or datamodule's) constructor annotations at compose time."""

from collections.abc import Sequence
from typing import Any, Literal

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from occbench.errors import ConfigError
from occbench.train import CONFIG_DIR
from occbench.utils.knobs import check_arguments, check_knobs, describe, matches


@pytest.mark.parametrize(("value", "hint", "expected"), [
    ("sum", Literal["sum", "mean"], True),
    ("avg", Literal["sum", "mean"], False),
    (True, Literal[1, 2], False),          # a bool is not the int 1 of an option list
    (2, float, True),                      # YAML writes 2 for 2.0
    (True, float, False),
    ("3.5", float, False),
    (1.5, int, False),
    (None, float | None, True),
    (None, float, False),
    (["warp", "lidar"], Sequence[Literal["warp", "lidar"]], True),
    (["warp", "lidr"], Sequence[Literal["warp", "lidar"]], False),
    ("warp", Sequence[str], False),        # a string is not a list of strings here
    ([1.0, None], Sequence[float | None], True),
    ((0.5, 1.0), tuple[float, ...], True),
    ({"lr": 1e-3}, dict, True),
    ("x", Any, True),
])
def test_matches_hand_cases(value, hint, expected):
    assert matches(value, hint) is expected
    assert matches(OmegaConf.create({"v": value}).v if isinstance(value, list | dict) else value, hint) is expected


def test_describe_names_the_options():
    assert describe(Literal["sum", "mean"]) == "one of 'sum', 'mean'"
    assert describe(float | None) == "a number or null"


class Stage:
    def __init__(self, info: object, *, mode: Literal["a", "b"] = "a", weight: float = 1.0) -> None:
        pass


class Child(Stage):
    def __init__(self, info: object, *, extra: int = 0, **rest) -> None:
        super().__init__(info, **rest)


def test_check_arguments_follows_kwargs_into_the_base_class_and_names_the_key():
    check_arguments(Child, {"extra": 1, "mode": "b", "weight": 2}, "model")
    with pytest.raises(ConfigError, match=r"^model\.mode='c': expected one of 'a', 'b' \(Child\)$"):
        check_arguments(Child, {"mode": "c"}, "model")
    with pytest.raises(ConfigError, match=r"^model\.wieght: not a setting of Child"):
        check_arguments(Child, {"wieght": 2.0}, "model")


def compose_train(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("train", overrides=list(overrides))


@pytest.mark.parametrize(("exp", "override", "message"), [
    ("vishall3d", "model.theta_a=abc", "model.theta_a='abc': expected a number"),
    ("vishall3d", "model.splat_reduction=avg", "model.splat_reduction='avg': expected one of 'sum', 'mean'"),
    ("warp", "model.depth_sup=[warp,lidr]", "model.depth_sup=['warp', 'lidr']: expected a list of"),
    ("warp", "data.batch_size=1.5", "data.batch_size=1.5: expected an integer"),
])
def test_a_bad_knob_value_is_refused_at_compose_time(exp, override, message):
    check_knobs(compose_train(f"exp={exp}"), "config")  # the shipped experiment passes
    with pytest.raises(ConfigError) as raised:
        check_knobs(compose_train(f"exp={exp}", override), "config")
    assert str(raised.value).startswith(f"config: {message}") and "\n" not in str(raised.value)


def test_a_stage_built_in_python_checks_its_own_and_its_base_classes_arguments():
    from occbench.stages.occlusion_mae import OcclusionMAEStage
    from test_vishall3d_stages import TINY, make_info

    OcclusionMAEStage(make_info(), **TINY)
    with pytest.raises(ConfigError, match=r"^model\.fuse='sum': expected one of 'concat', 'add'"):
        OcclusionMAEStage(make_info(), **TINY, fuse="sum")
    with pytest.raises(ConfigError, match=r"^model\.hard_lifting='ray': expected one of 'depth', 'project'"):
        OcclusionMAEStage(make_info(), **TINY, hard_lifting="ray")  # a VisFrontierStage argument
