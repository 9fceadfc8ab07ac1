"""One owner per setting: the option dataclasses validate, generate the CLI's flags, and the
shipped YAML files, launch files and nodes read their defaults from them."""

import argparse
import ast
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from vidpred_ros.apps.demo import DemoOptions
from vidpred_ros.apps.plan_demo import PlanDemoOptions
from vidpred_ros.assets import CONFIG
from vidpred_ros.bench.loader import LoaderBenchOptions
from vidpred_ros.bench.plan import PlanBenchOptions
from vidpred_ros.bench.rollout import BenchOptions
from vidpred_ros.cli import build_parser
from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import BatchOptions
from vidpred_ros.errors import InputError
from vidpred_ros.options import add_flags, check, flag_name, from_flags, option, settings
from vidpred_ros.pictures.counterfactual import PredictOptions
from vidpred_ros.plan.mpc import ControlOptions, PlannerOptions
from vidpred_ros.serve.core import RuntimeOptions, ServeOptions
from vidpred_ros.sim.record import SimulationOptions
from vidpred_ros.sim.task import PushTaskOptions, SimRobotOptions
from vidpred_ros.topics import Topics
from vidpred_ros.train.claims import ClaimsOptions
from vidpred_ros.train.evaluate import EvalOptions

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Example:
    count: int = option(3, "how many", low=1)
    rate: float = option(10.0, "in Hz", above=0.0)
    mode: str = option("a", "which", choices=("a", "b"))
    sizes: tuple[int, ...] = option((1, 2), "a list", low=0)
    on: bool = option(False, "a switch")

    def __post_init__(self) -> None:
        check(self)


@pytest.mark.parametrize("values,message", [
    ({"count": 0}, "count must be at least 1, got 0"),
    ({"count": 2.5}, "count must be an integer, got 2.5"),
    ({"count": True}, "count must be an integer, got True"),
    ({"rate": 0.0}, "rate must be above 0.0, got 0.0"),
    ({"rate": "fast"}, "rate must be a number, got 'fast'"),
    ({"rate": float("nan")}, "rate must be a number, got nan"),
    ({"mode": "c"}, "mode must be one of \\['a', 'b'\\], got 'c'"),
    ({"sizes": (1, -1)}, "sizes must be at least 0, got -1"),
    ({"sizes": 3}, "sizes must be a list, got 3"),
    ({"on": 1}, "on must be a bool, got 1"),
])
def test_options_refuse_bad_values_by_name(values: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        Example(**values)


def test_options_normalise_ints_to_floats_and_lists_to_tuples() -> None:
    example = Example(rate=5, sizes=[3, 4])
    assert example.rate == 5.0 and isinstance(example.rate, float) and example.sizes == (3, 4)


def test_flags_come_from_the_dataclass_and_unset_ones_keep_its_defaults() -> None:
    parser = argparse.ArgumentParser()
    add_flags(parser, Example)
    assert from_flags(Example, parser.parse_args([])) == Example()
    given = from_flags(Example, parser.parse_args(["--count", "5", "--sizes", "7,8", "--on", "--mode", "b"]))
    assert given == Example(count=5, sizes=(7, 8), on=True, mode="b")
    assert "how many (default: 3)" in parser.format_help()


VERB_OPTIONS = {
    "info": [BenchOptions.__mro__[1]], "bench": [BenchOptions], "simulate": [SimulationOptions],
    "bag2shards": [ConversionOptions, BatchOptions], "bench-loader": [LoaderBenchOptions], "eval": [EvalOptions],
    "predict": [PredictOptions], "claims": [ClaimsOptions], "demo": [DemoOptions], "bench-plan": [PlanBenchOptions],
    "plan-demo": [PlanDemoOptions, PlannerOptions, RuntimeOptions],
}


@pytest.mark.parametrize("verb,classes", VERB_OPTIONS.items())
def test_every_option_of_a_verb_has_its_flag(verb: str, classes: list) -> None:
    subparsers = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    parser = subparsers.choices[verb]
    flags = {s for action in parser._actions for s in action.option_strings}
    for cls in classes:
        assert {flag_name(f) for f, _ in settings(cls)} <= flags, cls.__name__


def test_bag2shards_without_flags_converts_with_the_library_defaults() -> None:
    args = build_parser("bag2shards").parse_args(["bag2shards", "some_bag", "--out", "x"])
    assert from_flags(ConversionOptions, args) == ConversionOptions()
    assert from_flags(BatchOptions, args) == BatchOptions()


#: node name in a parameter file -> the option classes it declares
NODE_OPTIONS = {"predictor": [ServeOptions], "planner": [PlannerOptions, ControlOptions],
                "sim_robot": [SimRobotOptions, PushTaskOptions]}


@pytest.mark.parametrize("name", ["predictor.yaml", "visual_mpc.yaml"])
def test_shipped_parameter_files_set_only_known_options_that_differ_from_the_defaults(name: str) -> None:
    for node, section in yaml.safe_load((CONFIG / name).read_text()).items():
        fields = {f.name: f for cls in NODE_OPTIONS[node] for f, _ in settings(cls)}
        for key, value in (section["ros__parameters"] or {}).items():
            assert key in fields, f"{name}: {node}.{key} is no parameter of the node"
            default = fields[key].default
            default = list(default) if isinstance(default, tuple) else default
            assert default is dataclasses.MISSING or value != default, f"{name}: {node}.{key} restates its default"


def _string_literals(path: Path) -> set[str]:
    return {n.value for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)}


def test_launch_files_and_nodes_take_topic_names_from_topics() -> None:
    names = {getattr(Topics(), f.name) for f in dataclasses.fields(Topics)}
    for path in [*(ROOT / "launch").glob("*.py"), *(ROOT / "vidpred_ros" / "ros").glob("*_node.py")]:
        assert _string_literals(path) & names == set(), path.name
    # Every topic, service and client of a node is a Topics name or the node's own private one.
    creators = {"create_subscription", "create_publisher", "create_client", "create_service"}
    for path in (ROOT / "vidpred_ros" / "ros").glob("*_node.py"):
        for call in ast.walk(ast.parse(path.read_text())):
            if isinstance(call, ast.Call) and getattr(call.func, "attr", None) in creators:
                name = call.args[1]
                from_mapping = any(word in ast.unparse(name) for word in ("mapping", "camera.topic")) or \
                    getattr(name, "id", "") == "topic"
                private = ast.unparse(name).startswith("f'{self.get_fully_qualified_name()}/")  # for a helper node
                assert (isinstance(name, ast.Attribute) and getattr(name.value, "id", "") == "TOPICS") or (
                    isinstance(name, ast.Constant) and name.value.startswith("~/")) or from_mapping or private, \
                    f"{path.name}:{call.lineno}"


def test_the_predictor_service_name_is_the_node_name_and_its_private_service() -> None:
    source = (ROOT / "vidpred_ros" / "ros" / "predictor_node.py").read_text()
    node, service = Topics().predict.strip("/").split("/")
    assert f'super().__init__("{node}"' in source
    assert f'f"{{self.get_fully_qualified_name()}}/{service}"' in source  # on the helper node, the node's own name


def test_the_simulator_mapping_uses_the_package_topic_names() -> None:
    from vidpred_ros.robot.mapping import RobotMapping
    sim, topics = RobotMapping.load("sim"), Topics()
    assert (sim.camera.topic, sim.state.topic, sim.action.topic, sim.events) == (
        topics.image, topics.pose, topics.command, topics.events)
