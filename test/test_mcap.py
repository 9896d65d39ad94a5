"""MCAP recording, inspection and replay, checked with independent readers."""
import json
import os
import signal
import time

import pytest
import yaml
from geometry_msgs.msg import Vector3Stamped
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg

from orbit_autonomy import cli
from orbit_autonomy.recording import mcap_io, msgdefs
from orbit_autonomy.ros.recorder_node import RecorderNode
from orbit_sim.ros import conversions as conv

from mcaputil import DEEP, MAKERS, _cmd, _diag, _odom, _p
from rosutil import (clean_shm, executor_with, ros_context, shm_files, spin_until,
                     start_process)

def _record_burst(path, n_each):
    """Publish a burst on three topics into an in-process recorder; return what was sent."""
    sent = {t: [] for t in MAKERS}
    with ros_context() as ctx:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            _p('output', str(path)), _p('topics', list(MAKERS)), _p('discovery_period_s', 0.1)])
        src = __import__('rclpy').create_node('source', context=ctx)
        pubs = {t: src.create_publisher(cls, t, DEEP) for t, (cls, _) in MAKERS.items()}
        written = {t: [] for t in MAKERS}           # what the recorder hands its writer
        write = rec.writer.write

        def spy(topic, data, *times):
            written[topic].append(bytes(data))
            write(topic, data, *times)
        rec.writer.write = spy
        with executor_with(ctx, rec, src) as ex:
            assert spin_until(ex, lambda: len(rec.subscribed) == 3 and all(
                p.get_subscription_count() for p in pubs.values()), 20)
            for k in range(n_each):
                for t, (_, make) in MAKERS.items():
                    # Publish serialized bytes so "what was published" is known to the bit
                    # (CDR padding bytes are unspecified, so re-serializing would differ).
                    data = serialize_message(make(k))
                    pubs[t].publish(data)
                    sent[t].append(data)
            total = 3 * n_each
            # Each topic's last message written: one publisher's messages come in order, so
            # everything before it on that topic has been written too.
            assert spin_until(ex, lambda: all(w and w[-1] == sent[t][-1]
                                              for t, w in written.items()), 60), \
                rec.writer.message_count
            # No duplicate or extra message: exactly what was sent, in order.
            assert written == sent and rec.writer.message_count == total
            rec.destroy_node()
            ex.remove_node(rec)
    return sent


@pytest.fixture(scope='module')
def burst_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('rec') / 'burst.mcap'
    sent = _record_burst(path, 400)
    return path, sent


def test_burst_recorded_exactly_and_bit_identical(burst_file):
    path, sent = burst_file
    got = {t: [] for t in MAKERS}
    with open(path, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages():
            got[channel.topic].append(message.data)
    for t in MAKERS:
        assert len(got[t]) == len(sent[t]) == 400
        assert got[t] == sent[t]                       # byte for byte, in order
    assert summary.statistics.message_count == 1200


def test_file_follows_rosbag2_mcap_conventions(burst_file):
    path, _ = burst_file
    with open(path, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == 'ros2'
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {'nav_msgs/msg/Odometry', 'geometry_msgs/msg/Vector3Stamped',
                            'diagnostic_msgs/msg/DiagnosticArray'}
    odom = schemas['nav_msgs/msg/Odometry']
    assert odom.encoding == 'ros2msg'
    text = odom.data.decode()
    assert text.startswith(msgdefs.find_interface_file('nav_msgs/msg/Odometry').read_text()
                           .rstrip('\n'))
    assert '=' * 80 + '\nMSG: geometry_msgs/PoseWithCovariance\n' in text
    assert '\nMSG: builtin_interfaces/Time\n' in text
    for ch in summary.channels.values():
        assert ch.message_encoding == 'cdr'
        qos = yaml.safe_load(ch.metadata['offered_qos_profiles'])
        # Offered QoS as the graph reports it (DDS discovery does not carry history or
        # depth, so they read 'unknown'/0, exactly as ros2 bag records them).
        assert qos[0]['reliability'] == 'reliable' and qos[0]['durability'] == 'volatile'
        assert qos[0]['history'] in ('keep_last', 'keep_all', 'unknown', 'system_default')
        assert set(qos[0]) == {'history', 'depth', 'reliability', 'durability', 'deadline',
                               'lifespan', 'liveliness', 'liveliness_lease_duration',
                               'avoid_ros_namespace_conventions'}
        assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
    bag = yaml.safe_load(meta['rosbag2']['serialized_metadata'])['rosbag2_bagfile_information']
    assert bag['message_count'] == 1200 and bag['storage_identifier'] == 'mcap'
    assert {t['topic_metadata']['name']: t['message_count']
            for t in bag['topics_with_message_count']} == {t: 400 for t in MAKERS}
    assert meta['rosbag2']['ROS_DISTRO'] == 'jazzy'


def test_independent_reader_rosbags_decodes_from_embedded_schemas(burst_file):
    from rosbags.highlevel import AnyReader
    path, sent = burst_file
    with AnyReader([path]) as reader:           # no typestore: types from the file
        conns = {c.topic: c for c in reader.connections}
        assert conns['/b/state'].msgtype == 'nav_msgs/msg/Odometry'
        assert conns['/b/state'].ext.offered_qos_profiles[0].reliability.name == 'RELIABLE'
        decoded = {t: [] for t in MAKERS}
        for conn, _t, raw in reader.messages():
            decoded[conn.topic].append(reader.deserialize(raw, conn.msgtype))
    for k in (0, 1, 199, 399):
        ours = deserialize_message(sent['/b/state'][k], Odometry)
        theirs = decoded['/b/state'][k]
        assert theirs.header.frame_id == ours.header.frame_id == 'eci'
        assert theirs.child_frame_id == 'b'
        assert theirs.header.stamp.sec == ours.header.stamp.sec
        assert theirs.header.stamp.nanosec == ours.header.stamp.nanosec
        assert theirs.pose.pose.position.x == ours.pose.pose.position.x
        assert theirs.twist.twist.linear.z == ours.twist.twist.linear.z
        assert list(theirs.pose.covariance) == list(ours.pose.covariance)
        c = decoded['/b/dv_command'][k]
        assert (c.vector.x, c.vector.z) == (_cmd(k).vector.x, _cmd(k).vector.z)
        d = decoded['/b/diag'][k]
        assert d.status[0].message == _diag(k).status[0].message
        assert d.status[0].values[0].value == str(k)


def test_info_reports_counts_and_json(burst_file, capsys):
    path, _ = burst_file
    assert cli.main(['info', str(path), '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['complete'] and out['message_count'] == 1200
    assert {t['topic']: t['count'] for t in out['topics']} == {t: 400 for t in MAKERS}
    assert out['compression'] == ['zstd'] and out['profile'] == 'ros2'
    assert cli.main(['info', str(path)]) == 0
    text = capsys.readouterr().out
    assert 'Topic: /b/state' in text and 'Count: 400' in text and 'INCOMPLETE' not in text


@pytest.mark.parametrize('cut_fraction', [0.3, 0.6, 0.95])
def test_truncated_file_is_read_to_its_last_intact_record(burst_file, tmp_path, capsys,
                                                          cut_fraction):
    path, sent = burst_file
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * cut_fraction)])
    res = mcap_io.scan(cut)
    assert not res.complete
    # Every recovered message is one that was sent, in order.
    got = [m.data for ch, m in mcap_io.iter_messages(cut) if ch.topic == '/b/state']
    assert got == sent['/b/state'][:len(got)]
    assert cli.main(['info', str(cut)]) == 1
    out = capsys.readouterr()
    assert 'INCOMPLETE' in out.out and f'recovered {res.message_count} messages' in out.out
    assert 'Traceback' not in out.out + out.err


def test_small_chunks_recover_most_of_a_cut_file(tmp_path):
    path = tmp_path / 'small.mcap'
    w = mcap_io.McapRecorderWriter(path, compression='lz4', chunk_size=2048,
                                   flush_interval_s=100)
    w.add_topic('/x', 'geometry_msgs/msg/Vector3Stamped')
    payloads = [serialize_message(_cmd(k)) for k in range(2000)]
    for k, b in enumerate(payloads):
        w.write('/x', b, k * 1000, k * 1000)
    w.close()
    data = path.read_bytes()
    cut = tmp_path / 'c.mcap'
    cut.write_bytes(data[:len(data) // 2])
    got = [m.data for _, m in mcap_io.iter_messages(cut)]
    # Half the bytes (the summary sits at the end) hold more than half the messages, less
    # at most the one cut chunk (2 KiB, ~45 messages).
    assert 950 < len(got) < 2000 and got == payloads[:len(got)]


def test_not_mcap_and_missing_file_get_one_sentence(tmp_path, capsys):
    bad = tmp_path / 'notes.mcap'
    bad.write_text('this is not a recording\n')
    assert cli.main(['info', str(bad)]) == 2
    err = capsys.readouterr().err
    assert 'is not an MCAP file' in err and err.count('\n') == 1
    assert cli.main(['info', str(tmp_path / 'missing.mcap')]) == 2
    assert 'does not exist' in capsys.readouterr().err
    proc = start_process('orbit_replay', '--ros-args', '-p', f'file:={bad}',
                         log=tmp_path / 'log')
    assert proc.wait(timeout=60) == 2
    text = (tmp_path / 'log').read_text()
    assert 'is not an MCAP file' in text and 'Traceback' not in text


def test_recorder_killed_keeps_everything_older_than_the_flush_interval(tmp_path):
    path = tmp_path / 'killed.mcap'
    flush_s = 0.5
    # Snapshot before any participant of this test exists: the killed recorder also keeps
    # the test's own port segments open, so those are only freed once both are gone.
    before = shm_files()
    try:
        _kill_recorder_mid_run(path, flush_s, tmp_path)
    finally:
        removed = clean_shm(before)
    res = mcap_io.scan(path)
    assert not res.complete
    # Compared as messages: CDR alignment padding is not always zeroed by the serializer.
    got = [deserialize_message(m.data, Odometry) for _, m in mcap_io.iter_messages(path)]
    got = got[next(i for i, msg in enumerate(got) if msg != _odom(WARM_UP)):]
    assert got[:300] == [_odom(k) for k in range(300)]  # all older than the flush interval
    assert removed                                # the killed process left segments behind
    assert not shm_files() - before               # ... and they are gone


def _recoverable(path) -> int:
    """Messages a reader gets back from a file that is still being written."""
    try:
        return sum(1 for _ in mcap_io.iter_messages(path))
    except (mcap_io.NotMcapError, FileNotFoundError):
        return 0


WARM_UP = 10_000          # the k of the warm-up messages (never one of the 400)


def _kill_recorder_mid_run(path, flush_s, tmp_path):
    with ros_context() as ctx:
        src = __import__('rclpy').create_node('source', context=ctx)
        pub = src.create_publisher(Odometry, '/k/state', DEEP)
        proc = start_process('orbit_recorder', '--ros-args', '-p', f'output:={path}',
                             '-p', 'topics:=[/k/state]', '-p', f'flush_interval_s:={flush_s}',
                             '-p', 'discovery_period_s:=0.1', log=tmp_path / 'rec.log')
        try:
            with executor_with(ctx, src) as ex:
                assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 30)
                # The writer can see the reader before the reader has matched the writer (a
                # loaded machine once lost the first messages so): warm-up messages until one
                # is on disk, then the 300.
                deadline = time.monotonic() + 30

                def warmed() -> bool:
                    pub.publish(serialize_message(_odom(WARM_UP)))   # raw, as the 300
                    return _recoverable(path) > 0 or time.monotonic() > deadline
                assert spin_until(ex, warmed, 40, step_s=0.2) and _recoverable(path) > 0
                first = [serialize_message(_odom(k)) for k in range(300)]
                for data in first:
                    pub.publish(data)
                # Wait until the recorder's periodic flush has put all 300 on disk.
                assert spin_until(ex, lambda: _recoverable(path) >= 300, 10 + 4 * flush_s,
                                  step_s=0.05)
                for k in range(300, 400):
                    pub.publish(_odom(k))
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL


def test_late_best_effort_publisher_is_recorded_too(tmp_path):
    """A publisher that appears after the subscription, offering best effort, is recorded."""
    path = tmp_path / 'late.mcap'
    with ros_context() as ctx:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            _p('output', str(path)), _p('topics', ['/q']), _p('discovery_period_s', 0.1)])
        src = __import__('rclpy').create_node('source', context=ctx)
        reliable = src.create_publisher(Vector3Stamped, '/q', DEEP)
        with executor_with(ctx, rec, src) as ex:
            assert spin_until(ex, lambda: reliable.get_subscription_count() > 0, 20)
            for k in range(10):
                reliable.publish(_cmd(k))
            assert spin_until(ex, lambda: rec.writer.message_count == 10, 10)
            late = src.create_publisher(Vector3Stamped, '/q', QoSProfile(
                depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
            assert spin_until(ex, lambda: late.get_subscription_count() > 0, 20)
            assert spin_until(ex, lambda: reliable.get_subscription_count() > 0, 20)
            for k in range(10, 20):
                late.publish(_cmd(k))
                reliable.publish(_cmd(k + 100))
            assert spin_until(ex, lambda: rec.writer.message_count == 30, 10), \
                rec.writer.message_count
            rec.destroy_node()
            ex.remove_node(rec)
    got = [m.data for _, m in mcap_io.iter_messages(path)]
    assert got[:10] == [serialize_message(_cmd(k)) for k in range(10)]
    assert sorted(got[10:]) == sorted([serialize_message(_cmd(k)) for k in range(10, 20)] +
                                      [serialize_message(_cmd(k + 100)) for k in range(10, 20)])


def test_second_type_on_a_topic_is_warned_about_and_not_recorded(tmp_path, capfd):
    path = tmp_path / 'types.mcap'
    with ros_context() as ctx:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            _p('output', str(path)), _p('topics', ['/m']), _p('discovery_period_s', 0.1)])
        src = __import__('rclpy').create_node('source', context=ctx)
        first = src.create_publisher(Vector3Stamped, '/m', DEEP)
        with executor_with(ctx, rec, src) as ex, ros_context() as other:
            assert spin_until(ex, lambda: first.get_subscription_count() > 0, 20)
            # Another participant: DDS refuses a second type on a topic within one.
            stranger = __import__('rclpy').create_node('stranger', context=other)
            stranger.create_publisher(Odometry, '/m', DEEP)
            assert spin_until(ex, lambda: len(dict(rec.get_topic_names_and_types())
                                                  .get('/m', [])) == 2, 10)
            # The recorder has seen the second type (and warned) before the first message.
            assert spin_until(ex, lambda: '/m' in rec._type_conflicts, 10)
            first.publish(_cmd(1))
            assert spin_until(ex, lambda: rec.writer.message_count == 1, 10)
            rec.destroy_node()
            ex.remove_node(rec)
    err = capfd.readouterr().err
    assert ('/m has publishers of nav_msgs/msg/Odometry besides geometry_msgs/msg/'
            'Vector3Stamped: only geometry_msgs/msg/Vector3Stamped is recorded') in err, err
    res = mcap_io.scan(path)
    assert [c.type_name for c in res.channels.values()] == ['geometry_msgs/msg/Vector3Stamped']


def test_with_sim_time_no_message_gets_a_zero_log_time(tmp_path):
    """Messages before the first /clock wait for it and carry its time, not 0."""
    path = tmp_path / 'clock.mcap'
    with ros_context() as ctx:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            _p('output', str(path)), _p('topics', ['/z/state']), _p('use_sim_time', True),
            _p('discovery_period_s', 0.1)])
        src = __import__('rclpy').create_node('source', context=ctx)
        pub = src.create_publisher(Odometry, '/z/state', DEEP)
        clock = src.create_publisher(ClockMsg, '/clock', QoSProfile(
            depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        with executor_with(ctx, rec, src) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0
                              and clock.get_subscription_count() > 0, 20)
            for k in range(5):
                pub.publish(_odom(k))
            assert spin_until(ex, lambda: rec.waiting_for_clock == 5, 10)
            assert rec.writer.message_count == 0            # held, not stamped 0
            clock.publish(ClockMsg(clock=conv.time_msg(1234.5)))
            assert spin_until(ex, lambda: rec.writer.message_count == 5, 10)
            clock.publish(ClockMsg(clock=conv.time_msg(1300.0)))
            assert spin_until(ex, lambda: rec.get_clock().now().nanoseconds >= 1300e9, 10)
            pub.publish(_odom(5))
            assert spin_until(ex, lambda: rec.writer.message_count == 6, 10)
            rec.destroy_node()
            ex.remove_node(rec)
    logs = [m.log_time for _, m in mcap_io.iter_messages(path)]
    assert logs == [1234_500_000_000] * 5 + [1300_000_000_000]


def test_channel_type_hash_is_the_publishers_and_matches_the_installed_one(burst_file):
    path, _ = burst_file
    res = mcap_io.scan(path)
    for ch in res.channels.values():
        assert ch.metadata['topic_type_hash'] == msgdefs.type_hash(ch.type_name)
        assert ch.metadata['topic_type_hash'].startswith('RIHS01_')


def test_damaged_chunk_is_reported_as_damage_and_a_library_bug_is_not(tmp_path, monkeypatch):
    path = tmp_path / 'small.mcap'
    w = mcap_io.McapRecorderWriter(path, compression='zstd', chunk_size=2048,
                                   flush_interval_s=100)
    w.add_topic('/x', 'geometry_msgs/msg/Vector3Stamped')
    for k in range(500):
        w.write('/x', serialize_message(_cmd(k)), k, k)
    w.close()
    with open(path, 'rb') as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    assert len(chunks) > 3
    third = chunks[2]                                # flip one byte in its compressed records
    data = bytearray(path.read_bytes())
    data[third.chunk_start_offset + third.chunk_length - 20] ^= 0xFF
    bad = tmp_path / 'flipped.mcap'
    bad.write_bytes(bytes(data))
    res = mcap_io.scan(bad)
    assert not res.complete
    assert res.message_count == chunks[1].message_end_time + 1    # the first two chunks
    assert res.error.startswith('damaged chunk: CRCValidationError') or \
        res.error.startswith('damaged chunk: ZstdError'), res.error

    def broken(*_a, **_k):                           # a defect in the reading library
        raise TypeError('unexpected keyword argument')
    monkeypatch.setattr(mcap_io, 'breakup_chunk', broken)
    with pytest.raises(TypeError):                   # not passed off as a damaged file
        mcap_io.scan(path)


def test_late_volatile_publisher_next_to_a_transient_local_one_is_recorded(tmp_path):
    from rclpy.qos import DurabilityPolicy
    path = tmp_path / 'tl.mcap'
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with ros_context() as ctx:
        src = __import__('rclpy').create_node('source', context=ctx)
        first = src.create_publisher(Vector3Stamped, '/l', latched)
        first.publish(_cmd(0))                       # latched: delivered to a late reader
        rec = RecorderNode(context=ctx, parameter_overrides=[
            _p('output', str(path)), _p('topics', ['/l']), _p('discovery_period_s', 0.1)])
        with executor_with(ctx, rec, src) as ex:
            assert spin_until(ex, lambda: rec.writer.message_count == 1, 20)
            late = src.create_publisher(Vector3Stamped, '/l', DEEP)      # volatile
            assert spin_until(ex, lambda: late.get_subscription_count() > 0, 20)
            late.publish(_cmd(1))
            assert spin_until(ex, lambda: rec.writer.message_count == 2, 10)
            rec.destroy_node()
            ex.remove_node(rec)
    assert [m.data for _, m in mcap_io.iter_messages(path)] == \
        [serialize_message(_cmd(0)), serialize_message(_cmd(1))]


def test_with_sim_time_and_no_clock_at_all_messages_get_system_time_at_the_end(tmp_path):
    import time as _time
    path = tmp_path / 'noclock.mcap'
    with ros_context() as ctx:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            _p('output', str(path)), _p('topics', ['/n/state']), _p('use_sim_time', True),
            _p('discovery_period_s', 0.1)])
        src = __import__('rclpy').create_node('source', context=ctx)
        pub = src.create_publisher(Odometry, '/n/state', DEEP)
        with executor_with(ctx, rec, src) as ex:
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 20)
            for k in range(3):
                pub.publish(_odom(k))
            assert spin_until(ex, lambda: rec.waiting_for_clock == 3, 10)
            t0 = _time.time_ns()
            rec.destroy_node()
            t1 = _time.time_ns()
            ex.remove_node(rec)
    logs = [m.log_time for _, m in mcap_io.iter_messages(path)]
    assert len(logs) == 3 and all(t0 <= t <= t1 for t in logs)
