"""Message definitions embedded in recordings: the installed .msg files, as rosbag2 writes them."""
import json

import pytest

from orbit_autonomy.recording import msgdefs




@pytest.mark.parametrize('line, kept', [
    ('string NAME="a # b"  # the name', 'string NAME="a # b"  '),
    ("string S='#' # c", "string S='#' "),
    ('string s "say \\"#1\\"" # d', 'string s "say \\"#1\\"" '),
    ('float64 x # plain comment', 'float64 x '),
    ('# only a comment', ''),
    ('int32 n', 'int32 n'),
])
def test_msg_comments_are_cut_outside_quotes_only(line, kept):
    assert msgdefs.strip_comment(line) == kept


RECORDED_TYPES = ['nav_msgs/msg/Odometry', 'std_msgs/msg/Float64MultiArray',
                  'trajectory_msgs/msg/MultiDOFJointTrajectory', 'geometry_msgs/msg/Vector3Stamped',
                  'diagnostic_msgs/msg/DiagnosticArray', 'rosgraph_msgs/msg/Clock']


@pytest.mark.parametrize('type_name', RECORDED_TYPES)
def test_definitions_of_recorded_types_match_the_installed_type_descriptions(type_name):
    """Every dependency the schema holds is the set the installed .json description lists."""
    desc = json.loads(msgdefs.find_interface_file(type_name, '.json').read_text())
    installed = {t['type_name'].replace('/msg/', '/')
                 for t in desc['type_description_msg']['referenced_type_descriptions']}
    deps = msgdefs.dependencies(type_name)
    assert len(deps) == len(set(deps)) and set(deps) == installed
    text = msgdefs.message_definition(type_name)
    for dep in deps:                                  # each one's text, verbatim
        body = msgdefs.find_interface_file(dep).read_text().rstrip('\n')
        assert f'{"=" * 80}\nMSG: {dep}\n{body}\n' in text


def test_dependencies_agree_with_rosidl_adapter_on_every_installed_msg():
    """An independent parser (rosidl_adapter, from the ROS wheels) on every .msg here."""
    parser = pytest.importorskip('rosidl_adapter.parser', reason='rosidl_adapter is the oracle')
    share = msgdefs.find_interface_file('std_msgs/msg/Header').parents[2]
    files = sorted(share.glob('*/msg/*.msg'))
    assert len(files) > 100                           # 223 in this venv
    for f in files:
        pkg, name = f.parts[-3], f.stem
        spec = parser.parse_message_string(pkg, name, f.read_text())
        theirs = [f'{fld.type.pkg_name}/{fld.type.type}' for fld in spec.fields
                  if not fld.type.is_primitive_type()]
        assert msgdefs._field_types(f.read_text(), pkg) == theirs, f
