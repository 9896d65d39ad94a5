"""What an ``except`` swallows is said (issue #21): type hashes, replay QoS, marker states."""
import logging
import math

import numpy as np
from rclpy.parameter import Parameter

from orbit_autonomy.recording import mcap_io, msgdefs
from orbit_autonomy.ros.replay_node import ReplayNode, qos_from_metadata
from orbit_sim.ros import conversions as conv
from orbit_sim.ros.interface import STATE_QOS
from orbit_sim.ros.markers_node import MarkersNode

from rosutil import ros_context


def _fake_type(tmp_path, monkeypatch, name: str, json_text: str | None) -> str:
    """A message type ``fake_msgs/msg/<name>`` installed under a prefix in ``tmp_path``."""
    share = tmp_path / 'share' / 'fake_msgs' / 'msg'
    share.mkdir(parents=True, exist_ok=True)
    (share / f'{name}.msg').write_text('float64 x\n')
    if json_text is not None:
        (share / f'{name}.json').write_text(json_text)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    return f'fake_msgs/msg/{name}'


def test_a_damaged_type_description_is_logged_and_a_missing_one_is_not(
        tmp_path, monkeypatch, caplog):
    caplog.set_level(logging.WARNING, logger=msgdefs.__name__)
    good = _fake_type(tmp_path, monkeypatch, 'Good', '{"type_hashes": [{"type_name": '
                      '"fake_msgs/msg/Good", "hash_string": "RIHS01_abc"}]}')
    missing = _fake_type(tmp_path, monkeypatch, 'NoJson', None)
    damaged = _fake_type(tmp_path, monkeypatch, 'Damaged', '{"type_hashes": [')
    assert msgdefs.type_hash(good) == 'RIHS01_abc'
    assert msgdefs.type_hash(missing) == ''
    assert not caplog.records                    # absent: nothing to say, as documented
    assert msgdefs.type_hash(damaged) == ''
    (rec,) = caplog.records
    assert rec.levelno == logging.WARNING
    assert rec.getMessage().startswith(f'{damaged}: the installed type description ')
    assert 'Damaged.json is not valid JSON' in rec.getMessage()


def test_replay_qos_from_profiles_that_are_not_yaml_is_warned_about():
    said = []
    qos = qos_from_metadata({'offered_qos_profiles': '- {reliability: [best_effort'},
                            said.append)
    assert qos.depth == 100 and qos.reliability.name == 'RELIABLE'   # the default
    assert len(said) == 1 and said[0].startswith('its offered_qos_profiles are not YAML (')
    said.clear()
    good = qos_from_metadata({'offered_qos_profiles': '- reliability: best_effort\n'
                                                      '  durability: volatile\n  depth: 5'},
                             said.append)
    assert good.reliability.name == 'BEST_EFFORT' and not said


def test_replay_node_names_the_topic_whose_qos_it_could_not_read(tmp_path, monkeypatch, capfd):
    path = tmp_path / 'bad_qos.mcap'
    monkeypatch.setattr(mcap_io, 'qos_to_yaml', lambda profiles: '- {depth: [1')
    w = mcap_io.McapRecorderWriter(path)
    w.add_topic('/q/state', 'nav_msgs/msg/Odometry', [STATE_QOS])
    w.write('/q/state', b'\x00\x01\x00\x00', 1, 1)
    w.close()
    with ros_context() as ctx:
        node = ReplayNode(context=ctx, parameter_overrides=[Parameter('file', value=str(path))])
        node.destroy_node()
    err = capfd.readouterr().err
    assert '/q/state: its offered_qos_profiles are not YAML (' in err, err
    assert err.count('offered_qos_profiles are not YAML') == 1, err


def test_markers_say_once_per_spacecraft_why_a_state_is_not_drawn(capfd):
    r, v = np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.5, 0.0])
    wrong = conv.state_to_odometry(r, v, 0.0, 'sat1')
    wrong.header.frame_id = 'map'
    with ros_context() as ctx:
        node = MarkersNode(context=ctx, parameter_overrides=[
            Parameter('spacecraft', value=['sat1', 'sat2'])])
        try:
            node._on_state('sat1', wrong)
            node._on_state('sat1', conv.state_to_odometry([math.nan, 0, 0], v, 60.0, 'sat1'))
            node._on_state('sat1', wrong)
            node._on_state('sat2', conv.state_to_odometry(r, [math.inf, 0, 0], 0.0, 'sat2'))
            node._on_state('sat2', conv.state_to_odometry(r, v, 0.0, 'sat2'))
            assert node.ignored_states == {'sat1': 3, 'sat2': 1}
            assert set(node.states) == {'sat2'}                  # the good one is drawn
        finally:
            node.destroy_node()
    lines = [ln for ln in capfd.readouterr().err.splitlines() if 'ignored a state' in ln]
    assert len(lines) == 2, lines
    assert "sat1: ignored a state (state frame is 'map', expected 'eci')" in lines[0]
    assert 'sat2: ignored a state (the state is not finite)' in lines[1]
