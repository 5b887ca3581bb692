"""The mapping keys urdf:, gyro_range: and action_clip: declare the envelopes of a log's channels,
converted like the channels (offset, scale); bad values name the key and the fix."""

from __future__ import annotations

import pytest
import yaml

from rapt.errors import ConfigError
from rapt.robot_io.mapping import load_mapping

pytest.importorskip("urdf_parser_py")

URDF = """<robot name="leg"><link name="a"/><link name="b"/><link name="c"/>
  <joint name="hip_joint" type="revolute"><parent link="a"/><child link="b"/>
    <limit lower="-1" upper="2" effort="30" velocity="10"/></joint>
  <joint name="knee_joint" type="revolute"><parent link="b"/><child link="c"/>
    <limit lower="0" upper="2.5" effort="50" velocity="12"/></joint>
</robot>"""


def _mapping(tmp_path, **top):
    (tmp_path / "robot").mkdir(exist_ok=True)
    (tmp_path / "robot" / "leg.urdf").write_text(URDF)
    d = {
        "joints": ["hip", "knee"],
        "observation": [
            {"names": "gyro_{axis}", "topic": "/imu", "field": "angular_velocity"},
            {"names": "q_{joint}", "topic": "/js", "field": "position", "joints": ["hip", "knee"],
             "offset": [0.5, 1.0]},
            {"names": "dq_{joint}", "topic": "/js", "field": "velocity", "joints": ["hip", "knee"],
             "scale": 2.0},
            {"names": "act_{joint}", "topic": "/act", "field": "data", "kind": "last_action",
             "index": [0, 1]},
        ],
        **top,
    }
    p = tmp_path / "map.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def test_urdf_gyro_range_and_action_clip_declare_every_channel(tmp_path):
    m = load_mapping(_mapping(tmp_path, urdf="robot/leg.urdf", gyro_range=34.9, action_clip=5))
    s = m.channel_schema()
    assert [c.name for c in s.channels if not c.has_envelope] == []
    assert (s["q_hip"].lo, s["q_hip"].hi) == (-1.5, 1.5)  # (raw - 0.5)
    assert (s["q_knee"].lo, s["q_knee"].hi) == (-1.0, 1.5)
    assert (s["dq_knee"].lo, s["dq_knee"].hi) == (-24.0, 24.0)  # raw * 2
    assert s["gyro_z"].hi == 34.9 and (s["act_hip"].lo, s["act_hip"].hi) == (-5.0, 5.0)


def test_without_the_keys_nothing_is_declared(tmp_path):
    s = load_mapping(_mapping(tmp_path)).channel_schema()
    assert not any(c.has_envelope for c in s.channels)


@pytest.mark.parametrize("top, words", [
    ({"urdf": "robot/missing.urdf"}, ["urdf", "missing.urdf", "not found"]),
    ({"gyro_range": -3}, ["gyro_range", "positive"]),
    ({"action_clip": "big"}, ["action_clip", "positive"]),
])  # fmt: skip
def test_bad_keys_name_the_key_and_the_fix(tmp_path, top, words):
    with pytest.raises(ConfigError) as e:
        load_mapping(_mapping(tmp_path, **top))
    assert all(w in str(e.value) for w in words), str(e.value)
