"""The mapping file: the built-in G1 mapping matches the simulator, and bad files fail clearly."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from rapt.errors import ConfigError
from rapt.robot_io.mapping import load_mapping, mapping_from_dict
from rapt.robot_io.unitree import G1_DEFAULT_POSE, G1_JOINTS, g1_mapping, g1_mapping_dict


def _minimal(**src):
    s = {"names": ["a", "b"], "topic": "/t", "field": "data", **src}
    return {"observation": [s]}


class TestBuiltinG1Mapping:
    def test_roles_and_joints_equal_the_simulator_schema(self):
        """The G1 mapping declares the same role and joint per channel as the simulator."""
        pytest.importorskip("mujoco")
        from rapt.sim.sensors import channel_schema

        got, want = g1_mapping().channel_schema(), channel_schema("velocity")
        assert [(c.role, c.joint) for c in got.channels] == [
            (c.role, c.joint) for c in want.channels
        ]

    def test_names_equal_the_simulator_layout(self):
        """The G1 mapping yields exactly the simulator's 96 observation and 29 action names."""
        pytest.importorskip("mujoco")
        from rapt.sim.scene import DEFAULT_POSE, JOINTS
        from rapt.sim.sensors import action_names, monitor_names

        m = g1_mapping()
        assert m.dim_names == monitor_names("velocity")
        assert m.action_names == action_names()
        assert g1_mapping(command=False).dim_names == monitor_names("dance")
        assert tuple(G1_JOINTS) == tuple(JOINTS)
        np.testing.assert_array_equal(G1_DEFAULT_POSE, DEFAULT_POSE)

    def test_yaml_round_trip(self, tmp_path):
        """The built-in mapping written as YAML loads back to the same sources."""
        p = tmp_path / "g1.yaml"
        p.write_text(yaml.safe_dump(g1_mapping_dict()))
        m = load_mapping(p)
        assert m.dim_names == g1_mapping().dim_names
        assert m.observation[3].index == list(range(29))
        np.testing.assert_array_equal(m.observation[3].offset, G1_DEFAULT_POSE)


class TestMappingErrors:
    @pytest.mark.parametrize(
        "extra, words",
        [
            ({"feild": "x"}, ["feild", "valid"]),
            ({"convert": "euler"}, ["convert", "euler", "gravity_from_quat_wxyz"]),
            ({"index": [0, 1, 2]}, ["index selects 3", "2 names"]),
            ({"index": "5-2"}, ["index", "5-2"]),
            ({"offset": [1, 2, 3]}, ["offset has 3 values"]),
            ({"lag": -1}, ["lag"]),
        ],
    )
    def test_bad_source_names_key_and_value(self, extra, words):
        """Each malformed entry raises ConfigError naming the entry, the key and the fix."""
        with pytest.raises(ConfigError) as e:
            mapping_from_dict(_minimal(**extra), source="m.yaml")
        msg = str(e.value)
        assert "m.yaml: observation[0]" in msg
        for w in words:
            assert w in msg

    def test_joint_pattern_needs_joints(self):
        """{joint} without a joints list says to add one."""
        with pytest.raises(ConfigError, match="joints:"):
            mapping_from_dict(
                {"observation": [{"names": "q_{joint}", "topic": "/t", "field": "q"}]}
            )

    def test_missing_file_and_bad_yaml(self, tmp_path):
        with pytest.raises(ConfigError, match="not found"):
            load_mapping(tmp_path / "nope.yaml")
        (tmp_path / "bad.yaml").write_text("observation: [\n  - x: 1\n bad")
        with pytest.raises(ConfigError, match="not valid YAML"):
            load_mapping(tmp_path / "bad.yaml")

    def test_layout_mismatch_lists_missing_names(self):
        """check_layout names the checkpoint dimensions the mapping does not provide."""
        m = mapping_from_dict(_minimal(), source="m.yaml")
        with pytest.raises(ConfigError, match=r"missing \['c'\]"):
            m.check_layout(["a", "b", "c"], None)
        m.check_layout(["b", "a"], None)  # any order is fine


class TestChannelSchemaFromMapping:
    def test_kinds_groups_envelope_and_units_become_the_schema(self):
        """kind -> role, group (one or per name), envelope (one pair or per name), joint, unit."""
        m = mapping_from_dict(
            {
                "joints": ["knee", "hip"],
                "envelope": {"q_hip": [-1.0, 1.0]},
                "observation": [
                    {
                        "names": "q_{joint}",
                        "topic": "/js",
                        "field": "position",
                        "joints": ["knee", "hip"],
                        "group": ["left_leg", "torso"],
                        "envelope": [-2.0, 2.0],
                        "unit": "rad",
                    },
                    {
                        "names": "tau_{joint}",
                        "topic": "/js",
                        "field": "effort",
                        "kind": "effort",
                        "index": [0, 1],
                        "envelope": [[-50, 50], [None, 80]],
                    },
                    {
                        "names": "g_{axis}",
                        "topic": "/imu",
                        "convert": "gravity_from_quat_xyzw",
                        "fields": [
                            "orientation.x",
                            "orientation.y",
                            "orientation.z",
                            "orientation.w",
                        ],
                    },
                    {"names": "w_{axis}", "topic": "/imu", "field": "angular_velocity"},
                ],
            }  # fmt: skip
        )
        sc = m.channel_schema()
        assert [sc[n].role for n in ("q_knee", "tau_hip", "g_x", "w_z")] == [
            "joint_pos", "joint_torque", "gravity", "gyro"]  # fmt: skip
        assert (sc["q_knee"].group, sc["q_hip"].group, sc["q_knee"].joint) == ("left_leg", "torso", "knee")
        assert (sc["q_knee"].lo, sc["q_hip"].lo, sc["q_hip"].hi) == (-2.0, -1.0, 1.0)
        assert (sc["tau_hip"].lo, sc["tau_hip"].hi, sc["q_knee"].unit) == (None, 80.0, "rad")
        assert sc["w_z"].axis == "z" and sc["w_z"].lo is None
        assert sc.names == m.dim_names

    @pytest.mark.parametrize(
        ("extra", "message"),
        [
            ({"envelope": [3, 1]}, r"lo=3.0 is not below hi=1.0"),
            ({"envelope": [[0, 1]]}, r"1 pairs for 2 names"),
            ({"envelope": "wide"}, r"write \[lo, hi\]"),
            ({"group": ["a"]}, r"a list of 2 \(one per name\)"),
            ({"group": "legs"}, r"group: 'legs' is not a body part; choose one of left_leg"),
            ({"kind": "torq"}, r"kind='torq'; choose one of"),
            ({"joints": ["a"]}, r"joints lists 1 joints for 2 names"),
            ({"joints": ["a", "b"], "index": [0, 1]}, r"'joints:' .* or 'index:', not both"),
        ],
    )
    def test_bad_declarations_name_the_key_and_the_fix(self, extra, message):
        with pytest.raises(ConfigError, match=message):
            mapping_from_dict(_minimal(**extra), source="m.yaml")

    def test_bad_clock_and_unknown_envelope_names_are_refused(self):
        with pytest.raises(ConfigError, match=r"clock='gps'; choose one of \['header', 'log'\]"):
            mapping_from_dict({**_minimal(), "clock": "gps"})
        with pytest.raises(ConfigError, match=r"envelope names \['c'\]"):
            mapping_from_dict({**_minimal(), "envelope": {"c": [0, 1]}})

    def test_four_quaternion_fields_convert_to_three_names(self):
        """'fields: [orientation.x .. w]' with a converter is 4 paths for 3 names, not an error."""
        m = mapping_from_dict(
            {
                "observation": [
                    {
                        "names": "g_{axis}",
                        "topic": "/imu",
                        "convert": "gravity_from_quat_xyzw",
                        "fields": [f"orientation.{c}" for c in "xyzw"],
                    }
                ]
            }  # fmt: skip
        )
        assert m.dim_names == ["g_x", "g_y", "g_z"]
        with pytest.raises(ConfigError, match="4 fields for 3 names"):
            mapping_from_dict(
                {
                    "observation": [
                        {
                            "names": "g_{axis}",
                            "topic": "/imu",
                            "fields": [f"orientation.{c}" for c in "xyzw"],
                        }
                    ]
                }  # fmt: skip
            )
