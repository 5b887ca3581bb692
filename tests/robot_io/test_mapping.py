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
