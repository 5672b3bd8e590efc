"""The Foxglove layout in the repo plots only topics and fields the recorder writes."""

from __future__ import annotations

import json
import re
from pathlib import Path

from irb6_hil.record.cycle_record import RecordLayout
from irb6_hil.record.signals import CHANNELS, EVENTS, GAP, JOINTS

LAYOUT_FILE = Path(__file__).resolve().parents[2] / "foxglove" / "irb6-hil-layout.json"
PATH = re.compile(r"^(?P<topic>/[\w/]+)\.(?P<key>\w+)(?:\[(?P<index>\d+)\])?$")


def _panel_ids(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict)
    return _panel_ids(node["first"]) + _panel_ids(node["second"])


def test_every_message_path_exists() -> None:
    """Each plotted path names a recorded topic, one of its keys and an index inside the array."""
    layout = json.loads(LAYOUT_FILE.read_text())
    sizes = RecordLayout()
    fields = {c.topic: {f.key: (f.size, sizes.size(f.size)) for f in c.fields} for c in CHANNELS}
    checked = 0
    for panel_id, config in layout["configById"].items():
        for entry in config.get("paths", []):
            match = PATH.match(entry["value"])
            assert match, entry["value"]
            size, count = fields[match["topic"]][match["key"]]
            if match["index"] is None:
                assert size is None, entry["value"]
            else:
                assert int(match["index"]) < count, entry["value"]
            checked += 1
        if panel_id.startswith("RosOut"):
            assert config["topicToRender"] == EVENTS
    assert checked > 20
    assert sorted(_panel_ids(layout["layout"])) == sorted(layout["configById"])
    assert any(c.get("topicPath") == GAP for c in layout["configById"].values())


def test_a_panel_plots_every_joint_angle() -> None:
    """One plot shows all five logged joint angles (what a joint-limit trip is read from)."""
    layout = json.loads(LAYOUT_FILE.read_text())
    plotted = {e["value"] for c in layout["configById"].values() for e in c.get("paths", [])}
    assert {f"{JOINTS}.position[{i}]" for i in range(5)} <= plotted
