"""The docs against the code: every flag they name exists (for the verb they name it with), the figures
they quote are what the code computes, and they speak of the project alone."""

import argparse
import re
from pathlib import Path

import pytest

from vidpred_ros.cli import build_parser
from vidpred_ros.model import ModelConfig, build_model
from vidpred_ros.model.flops import model_info

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: Flags of other tools the docs quote (pip, colcon, rosdep, ros2, torchrun).
OTHER_TOOLS = {"--symlink-install", "--system-site-packages", "--ros-args", "--params-file", "--index-url",
               "--from-paths", "--ignore-src", "--help", "--nproc_per_node", "--base-paths", "--no-daemon",
               "--spin-time", "--truncate-length", "--full-length", "--once", "--no-deps"}


def verb_flags() -> dict[str, set[str]]:
    def subparsers(parser):
        return next((a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction)), {})

    flags = {}
    for name, sub in subparsers(build_parser()).items():
        found = {o for a in sub._actions for o in a.option_strings}
        for inner in subparsers(sub).values():  # vidpred ros build|env|run
            found |= {o for a in inner._actions for o in a.option_strings}
        flags[name] = found | {f"--no-{o[2:]}" for o in found}
    return flags


def spans(text: str) -> list[str]:
    """Inline code and the lines of code blocks."""
    blocks = re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S)
    inline = re.findall(r"`([^`\n]+)`", re.sub(r"```.*?```", "", text, flags=re.S))
    return [line for block in blocks for line in block.splitlines()] + inline


def test_every_flag_the_docs_name_exists_for_its_verb() -> None:
    flags = verb_flags()
    everything = set().union(*flags.values()) | OTHER_TOOLS
    problems = []
    for path in DOCS:
        for span in spans(path.read_text()):
            code = re.sub(r"(ros run|ros2 run vidpred_ros) \w+.*", r"\1", span.split("#")[0])  # the node's own flags
            for flag in re.findall(r"(?<![\w-])--[a-z][\w-]*", code):
                if flag not in everything:
                    problems.append(f"{path.name}: {flag} in {span.strip()[:80]!r}")
            for verb, rest in re.findall(r"\bvidpred ([a-z][a-z-]*)((?:\s+[^|;&#]*)?)", code):
                for flag in re.findall(r"(?<![\w-])--[a-z][\w-]*", rest):
                    if verb in flags and flag not in flags[verb] and flag not in OTHER_TOOLS:
                        problems.append(f"{path.name}: vidpred {verb} has no {flag}: {span.strip()[:80]!r}")
    assert problems == []


def test_the_figures_the_docs_quote_are_the_codes() -> None:
    text = (ROOT / "docs" / "paper.md").read_text()
    info = {kind: model_info(build_model(ModelConfig.for_name(kind, "paper"))) for kind in ("cdna", "dna", "stp")}
    counts = re.search(r"CDNA ([\d,]+) parameters, DNA ([\d,]+), STP ([\d,]+)", text).groups()
    assert [int(c.replace(",", "")) for c in counts] == [info[k]["parameters"] for k in ("cdna", "dna", "stp")]
    gmac, share = re.search(r"about ([\d.]+) GMAC .* per predicted frame, (\d+) % of it in the ConvLSTM gates",
                            text).groups()
    assert float(gmac) == pytest.approx(info["cdna"]["macs_per_frame"] / 1e9, abs=0.005)
    assert int(share) == round(100 * info["cdna"]["convlstm_share"])


def test_the_docs_speak_of_the_project_alone() -> None:
    process = re.compile(r"\bissues?'?s?\b|\bsessions?\b|\bthe round\b|\bthis round\b|\b\d+ s target\b|"
                         r"\bthe (issue|task)'s\b", re.I)
    offenders = [f"{path.name}:{n}: {line.strip()[:90]}" for path in DOCS
                 for n, line in enumerate(path.read_text().splitlines(), 1) if process.search(line)]
    assert offenders == []


def test_the_ros_parameter_tables_list_every_parameter_with_its_default() -> None:
    from dataclasses import MISSING

    from vidpred_ros.collect.collector import CollectorOptions
    from vidpred_ros.options import settings
    from vidpred_ros.plan.mpc import ControlOptions, PlannerOptions
    from vidpred_ros.serve.core import ServeOptions
    from vidpred_ros.sim.task import PushTaskOptions, SimRobotOptions

    text = (ROOT / "docs" / "ros.md").read_text()
    rows = dict(re.findall(r"^\| `(\w+)` \| `([^`]*)` \|", text, flags=re.M))
    for cls in (ServeOptions, PlannerOptions, ControlOptions, SimRobotOptions, PushTaskOptions, CollectorOptions):
        for field, _ in settings(cls):
            default = field.default
            shown = ("required" if default is MISSING else "[" + ", ".join(map(str, default)) + "]"
                     if isinstance(default, tuple) else '""' if default == "" else
                     str(default).lower() if isinstance(default, bool) else str(default))
            assert rows.get(field.name) == shown, (cls.__name__, field.name, rows.get(field.name), shown)
