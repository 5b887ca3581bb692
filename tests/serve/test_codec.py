"""The unitree_hg types, their fixed-layout codec and CRC, and the G1 observation mapping."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cyclonedds", reason="rapt serve needs the dds extra: pip install 'rapt-monitor[dds]'")

from rapt.serve import codec, idl  # noqa: E402


class TestUnitreeInterface:
    def test_type_names_and_c_layout_match_unitree_hg(self):
        """Type names, field order and C struct sizes are those of unitree_hg::msg::dds_."""
        assert idl.LowState_.__idl_typename__ == "unitree_hg.msg.dds_.LowState_"
        assert idl.LowCmd_.__idl_typename__ == "unitree_hg.msg.dds_.LowCmd_"
        ls = codec.c_dtype(idl.LowState_)
        assert ls.names == ("version", "mode_pr", "mode_machine", "tick", "imu_state",
                            "motor_state", "wireless_remote", "reserve", "crc")
        assert codec.c_dtype(idl.MotorState_).names == (
            "mode", "q", "dq", "ddq", "tau_est", "temperature", "vol", "sensor", "motorstate",
            "reserve")
        assert codec.c_dtype(idl.MotorCmd_).names == ("mode", "q", "dq", "tau", "kp", "kd", "reserve")
        assert codec.c_dtype(idl.IMUState_).names == (
            "quaternion", "gyroscope", "accelerometer", "rpy", "temperature")
        assert (ls.itemsize, codec.c_dtype(idl.LowCmd_).itemsize) == (2092, 1004)
        assert codec.c_dtype(idl.MotorState_).itemsize == 56
        assert codec.c_dtype(idl.MotorCmd_).itemsize == 28
        assert (ls.fields["tick"][1], ls.fields["imu_state"][1], ls.fields["motor_state"][1],
                ls.fields["crc"][1]) == (12, 16, 72, 2088)
        assert ls["motor_state"].shape == (35,)
        from cyclonedds.idl._type_normalize import get_extended_type_hints

        hints = get_extended_type_hints(idl.LowState_)
        assert hints["mode_machine"].__metadata__ == ("byte",)  # IDL octet, as Unitree declares
        assert hints["tick"].__metadata__ == ("uint32",)

    def test_fast_codec_equals_cyclonedds_serialisation(self, rng):
        """decode/encode give exactly what cyclonedds-python serialises, both directions."""
        m = idl.LowState_(tick=123456, mode_machine=5, version=[1, 2])
        m.imu_state.quaternion = rng.normal(size=4).astype(np.float32).tolist()
        m.imu_state.temperature = -7
        for i, ms in enumerate(m.motor_state):
            ms.q, ms.dq, ms.mode = float(np.float32(rng.normal())), float(np.float32(i)), i
            ms.temperature, ms.reserve = [i, -i], [i, 1, 2, 3]
        m.wireless_remote = bytes(range(40))  # cyclonedds decodes uint8[40] as bytes
        payload = m.serialize()
        rec = codec.decode(idl.LowState_, payload)
        assert codec.encode(idl.LowState_, rec) == payload
        back = idl.LowState_.deserialize(codec.encode(idl.LowState_, rec))
        assert back == m
        c = idl.LowCmd_(mode_machine=3)
        c.motor_cmd[7].kd, c.motor_cmd[7].q, c.motor_cmd[34].reserve = 2.5, -0.25, 9
        assert codec.encode(idl.LowCmd_, codec.decode(idl.LowCmd_, c.serialize())) == c.serialize()
        for msg in (m, c):  # XCDR2 (a length header before struct arrays) decodes the same
            a = codec.decode(type(msg), msg.serialize(use_version_2=True))
            assert a.tobytes() == codec.decode(type(msg), msg.serialize()).tobytes()

    def test_crc_equals_the_bitwise_firmware_algorithm(self, rng):
        """The table CRC equals the bit-by-bit CRC-32 (0x04C11DB7) over all words but the last."""
        rec = codec.empty(idl.LowCmd_)
        rec["motor_cmd"]["q"] = rng.normal(size=35)
        words = rec.reshape(1).view(np.uint8).view("<u4")
        assert codec.crc_of(rec) == codec.crc32_reference(words[:-1])
        assert codec.crc32_words(np.array([0x12345678], np.uint32)) == codec.crc32_reference([0x12345678])
        codec.seal(rec)
        assert codec.crc_ok(rec)
        rec["motor_cmd"]["kp"][3] = 1.0
        assert not codec.crc_ok(rec)


class TestG1Mapping:
    def test_lowstate_round_trip_gives_the_monitor_observation(self, g1_nominal):
        """An episode -> LowState_/LowCmd_/Twist_ -> the built-in mapping gives the same obs."""
        from rapt.robot_io.unitree import G1_DEFAULT_POSE, g1_mapping
        from rapt.serve.g1 import (
            G1Layout,
            lowcmd_from_targets,
            lowstate_from_obs,
            twist_from_command,
        )

        names = g1_nominal.dim_names
        col = {n: i for i, n in enumerate(names)}
        lay = G1Layout(g1_mapping(), names, g1_nominal.action_names)
        obs, act = g1_nominal.obs[0], g1_nominal.actions[0]
        for t in range(3):
            st = codec.decode(idl.LowState_, codec.encode(idl.LowState_, lowstate_from_obs(obs[t], col, t)))
            cmd = lowcmd_from_targets(G1_DEFAULT_POSE + 0.25 * act[t], np.zeros(29), np.zeros(29))
            o, a = lay.assemble(st, cmd, twist_from_command(obs[t, [col["cmd_vx"], col["cmd_vy"], col["cmd_yaw"]]]))
            want = obs[t].copy()
            lagged = [col[n] for n in names if n.startswith("act_")]
            want[lagged] = act[t - 1] if t else 0.0  # lag 1, 0 at a segment start
            np.testing.assert_allclose(o, want, atol=2e-6)
            np.testing.assert_allclose(a, act[t], atol=2e-6)


def test_serving_never_imports_torch(g1_ckpt_dir):
    """The serve stack (types, codec, mapping, server, CLI) and its monitor load without torch."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch' or name.startswith('torch.'):\n"
        "            raise ImportError('torch is blocked')\n"
        "sys.meta_path.insert(0, Block())\n"
        "import rapt.serve.server, rapt.serve.replay, rapt.cli.serve\n"
        "from rapt.monitor import Monitor\n"
        f"Monitor.from_checkpoint({str(g1_ckpt_dir)!r})\n"
        "assert 'torch' not in sys.modules\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]


def test_cli_serve_says_how_to_choose_a_transport(g1_ckpt_dir):
    """``rapt serve CKPT`` without a transport exits 2 and names the flag to add."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "rapt.cli.main", "serve", str(g1_ckpt_dir)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "add --dds" in out.stdout + out.stderr
