"""typed_json: what ``dump`` writes, ``load`` reads back; what is missing or wrong is named."""

import json
from dataclasses import dataclass

import pytest

from vidpred_ros.errors import InputError
from vidpred_ros.typed_json import dump, load


@dataclass(frozen=True)
class Inner:
    ratio: float | None          # optional, no default: ``dump`` leaves it out when None
    steps: tuple[float, ...]


@dataclass(frozen=True)
class Outer:
    name: str
    parts: dict[str, Inner]
    note: str | None = None


def test_dump_then_load_round_trips_none_fields_left_out() -> None:
    report = Outer("claims", {"cdna": Inner(None, (1.0, 2.5)), "dna": Inner(0.9, ())})
    text = json.dumps(dump(report))
    assert "ratio" not in json.loads(text)["parts"]["cdna"] and "note" not in text
    assert load(Outer, json.loads(text), "report.json") == report


def test_missing_and_wrong_fields_are_named() -> None:
    with pytest.raises(InputError, match=r"report.json.parts.cdna lacks the field 'steps'"):
        load(Outer, {"name": "x", "parts": {"cdna": {"ratio": 1.0}}}, "report.json")
    with pytest.raises(InputError, match=r"report.json lacks the field 'name'"):
        load(Outer, {"parts": {}}, "report.json")
    with pytest.raises(InputError, match=r"report.json.parts.cdna.ratio must be"):
        load(Outer, {"name": "x", "parts": {"cdna": {"ratio": "high", "steps": []}}}, "report.json")
