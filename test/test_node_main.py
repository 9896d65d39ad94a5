"""How the console scripts end: exit codes, one-sentence errors, signals (as processes).

``orbit_sim.ros.node_main.run_node`` is the one ``main()`` of every node; these
tests start the console scripts (or a two-line script around ``run_node``)
the way a user or ``ros2 run`` does and check what the user sees.
"""
import os
import signal
import subprocess
import time

import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg

from orbit_autonomy.recording import mcap_io
from orbit_sim.ros import conversions as conv
from orbit_sim.ros.sim_node import CLOCK_QOS, STATE_QOS

from rosutil import executor_with, ros_context, spin_until, start_process, stop_process


def _run(tmp_path, exe, *args, timeout_s=30.0):
    """Start a console script, wait for it to exit; (exit code, its output, wall seconds)."""
    log = tmp_path / f'{exe}.{time.monotonic_ns()}.log'
    t0 = time.monotonic()
    proc = start_process(exe, *args, log=log)
    try:
        code = proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        stop_process(proc)
        pytest.fail(f'{exe} {" ".join(args)} did not exit within {timeout_s} s: '
                    f'{log.read_text()[-1500:]}')
    return code, log.read_text(), time.monotonic() - t0


@pytest.mark.parametrize('args, expected', [
    (['-p', 'spacecraft:=[sät1]'],
     "orbit_sim: spacecraft name 'sät1' is not a ROS name token [A-Za-z][A-Za-z0-9_]*"),
    (['-r', 'foo'], "orbit_sim: cannot parse the --ros-args: Couldn't parse remap rule: '-r foo'"),
    (['-p'], 'orbit_sim: cannot parse the --ros-args: Couldn\'t parse trailing -p flag'),
    (['--params-file', '/nonexistent/params.yaml'],
     "orbit_sim: cannot parse the --ros-args: Couldn't parse params file"),
    (['--log-level', 'loud'], "orbit_sim: cannot parse the --ros-args: Couldn't parse log level"),
])
def test_bad_ros_args_are_one_sentence_and_exit_2(tmp_path, args, expected):
    code, text, _ = _run(tmp_path, 'orbit_sim', '--ros-args', *args)
    assert code == 2, text
    assert text.startswith(expected), text
    assert text.count('\n') == 1 and 'Traceback' not in text and '.c:' not in text, text


def test_recorder_on_an_unwritable_output_exits_2_at_once(tmp_path):
    missing = tmp_path / 'no' / 'such' / 'x.mcap'
    code, text, wall_s = _run(tmp_path, 'orbit_recorder', '--ros-args', '-p',
                              f'output:={missing}')
    assert code == 2, text
    assert text == (f'orbit_recorder: cannot record to {missing}: the folder {missing.parent} '
                    'does not exist\n')
    assert not (tmp_path / 'no').exists()          # no folder was made on the fly
    assert wall_s < 10.0                           # ~0.8 s here: it does not wait for anything
    a_file = tmp_path / 'plain.txt'
    a_file.write_text('x')
    code, text, _ = _run(tmp_path, 'orbit_recorder', '--ros-args', '-p',
                         f'output:={a_file}/x.mcap')
    assert code == 2 and text.startswith(f'orbit_recorder: cannot record to {a_file}/x.mcap'), text
    assert text.count('\n') == 1 and 'Traceback' not in text


_FAILING_RECORDER = '''
import sys
from orbit_autonomy.ros.recorder_node import RecorderNode
from orbit_sim.ros.node_main import run_node

def make():
    node = RecorderNode()
    def check():                     # an invariant that breaks in the middle of the run
        if node.writer.message_count >= 20:
            raise ValueError('invariant broken after 20 messages')
    node.create_timer(0.02, check)
    return node

sys.exit(run_node('orbit_recorder', make))
'''


def test_failure_while_running_is_exit_1_with_where_and_the_recording_is_closed(tmp_path):
    """A ValueError during spin is a run-time failure, not 'bad parameter' (exit 2)."""
    path = tmp_path / 'fail.mcap'
    log = tmp_path / 'fail.log'
    with ros_context() as ctx:
        src = __import__('rclpy').create_node('source', context=ctx)
        pub = src.create_publisher(Odometry, '/f/state', STATE_QOS)
        proc = start_process('python', '-c', _FAILING_RECORDER, '--ros-args',
                             '-p', f'output:={path}', '-p', 'topics:=[/f/state]',
                             '-p', 'discovery_period_s:=0.1', log=log)
        sent = []
        try:
            with executor_with(ctx, src) as ex:
                assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 30)
                k = 0
                # Publish until the recorder stops (after 20 messages); 10 ms apart.
                while proc.poll() is None and k < 3000:
                    data = serialize_message(
                        conv.state_to_odometry([7000.0 + k, 0, 0], [0, 7.5, 0], k, 'f'))
                    pub.publish(data)
                    sent.append(data)
                    k += 1
                    ex.spin_once(timeout_sec=0.01)
            code = proc.wait(timeout=20)
        finally:
            stop_process(proc)
    text = log.read_text()
    assert code == 1, text
    assert ('run-time failure, stopping: ValueError: invariant broken after 20 messages '
            '(at <string>:') in text, text
    assert 'Traceback' not in text
    res = mcap_io.scan(path)
    assert res.complete, res.error                 # footer and summary written
    got = [m.data for _, m in mcap_io.iter_messages(path)]
    assert len(got) >= 20 and got == sent[:len(got)]


def _signal_twice(proc, first, second) -> bool:
    """A signal, then another while the process is shutting down (what ros2 run can do);
    False if the process had exited before the second could be sent."""
    os.killpg(proc.pid, first)
    # Stimulus timing, not synchronisation: the nodes take 0.3-0.5 s to exit after the first
    # signal (measured), so the second lands during clean-up, ten times that margin.
    time.sleep(0.03)
    if proc.poll() is not None:
        return False
    os.killpg(proc.pid, second)
    return True


@pytest.mark.parametrize('first, second', [(signal.SIGINT, signal.SIGINT),
                                           (signal.SIGTERM, signal.SIGINT)])
def test_double_signal_shuts_sim_and_recorder_down_cleanly(tmp_path, first, second):
    path = tmp_path / 'sig.mcap'
    sim = start_process('orbit_sim', '--ros-args', '-p', 'spacecraft:=[sat1]',
                        log=tmp_path / 'sim.log')
    rec = start_process('orbit_recorder', '--ros-args', '-p', f'output:={path}',
                        '-p', 'topics:=[/clock,/sat1/state]', '-p', 'discovery_period_s:=0.1',
                        log=tmp_path / 'rec.log')
    try:
        with ros_context() as ctx:
            probe = __import__('rclpy').create_node('probe', context=ctx)
            states, clocks = [], []
            probe.create_subscription(Odometry, '/sat1/state', states.append, STATE_QOS)
            probe.create_subscription(ClockMsg, '/clock', clocks.append, CLOCK_QOS)
            with executor_with(ctx, probe) as ex:
                # The recorder is subscribed (2 = it and the probe), then two more of the
                # states the holding sim re-sends every wall second have gone out.
                assert spin_until(ex, lambda: probe.count_subscribers('/sat1/state') >= 2
                                  and states, 40)
                n = len(states)
                assert spin_until(ex, lambda: len(states) >= n + 2, 10)
        sent = [_signal_twice(p, first, second) for p in (sim, rec)]
        codes = [p.wait(timeout=15) for p in (sim, rec)]
    finally:
        for p in (sim, rec):
            stop_process(p)
    logs = {n: (tmp_path / f'{n}.log').read_text() for n in ('sim', 'rec')}
    assert sent == [True, True], 'a process exited before its second signal'
    assert codes == [0, 0], (codes, logs)
    for text in logs.values():
        assert 'Traceback' not in text and 'RCLError' not in text, text
        assert 'context is invalid' not in text and 'context is not valid' not in text, text
    res = mcap_io.scan(path)
    assert res.complete, res.error
    counts = {c.topic: c.count for c in res.channels.values()}
    assert counts.get('/sat1/state', 0) >= 1 and counts.get('/clock', 0) >= 1, counts


def test_replay_failing_while_running_exits_1(tmp_path):
    """A looping replay whose file disappears fails its next pass: exit 1, said as such."""
    path = tmp_path / 'gone.mcap'
    w = mcap_io.McapRecorderWriter(path, flush_interval_s=10)
    w.add_topic('/g/state', 'nav_msgs/msg/Odometry', [STATE_QOS])
    for k in range(20):                                  # 20 messages over 1 s of log time
        w.write('/g/state', serialize_message(
            conv.state_to_odometry([7000.0, 0, 0], [0, 7.5, 0], k, 'g')), k * 50_000_000, 1)
    w.close()
    log = tmp_path / 'replay.log'
    proc = start_process('orbit_replay', '--ros-args', '-p', f'file:={path}',
                         '-p', 'loop:=true', log=log)
    try:
        with ros_context() as ctx:
            probe = __import__('rclpy').create_node('probe', context=ctx)
            got = []
            probe.create_subscription(Odometry, '/g/state', got.append, STATE_QOS)
            with executor_with(ctx, probe) as ex:
                assert spin_until(ex, lambda: got, 30)   # the first pass is playing
                path.unlink()                            # the next pass cannot open it
                code = proc.wait(timeout=20)
    finally:
        stop_process(proc)
    text = log.read_text()
    assert code == 1, text
    assert 'run-time failure, replay stopped: FileNotFoundError' in text, text
    assert 'Traceback' not in text
