"""The protocol parser and validation: plain pytest plus hypothesis fuzzing."""

import json

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from kamanbare_mission import protocol as p


def req(**kw):
    return json.dumps(kw).encode()


def test_valid_request_parsed_and_defaults_filled():
    r = p.parse_request(req(id=7, command='descend', args={}))
    assert (r.id, r.command, r.args) == (7, 'descend', {'height': 0.0})
    r = p.parse_request(req(id='a', command='climb_to', args={'height': 2}))
    assert r.args == {'height': 2.0} and isinstance(r.args['height'], float)
    assert p.parse_request(req(id='x', command='status')).args == {}


@pytest.mark.parametrize('line, code', [
    (b'{nope', p.PARSE_ERROR),
    (b'\xff\xfe', p.PARSE_ERROR),
    (b'{"id": 1, "command": "climb_to", "args": {"height": NaN}}', p.PARSE_ERROR),
    (b'[' * 100000, p.LINE_TOO_LONG),
    (b'[' * 60000, p.PARSE_ERROR),
    (b'[1, 2]', p.INVALID_REQUEST),
    (b'{"command": "status"}', p.INVALID_REQUEST),
    (b'{"id": true, "command": "status"}', p.INVALID_REQUEST),
    (b'{"id": 1e3, "command": "status"}', p.INVALID_REQUEST),
    (b'{"id": 9007199254740993, "command": "status"}', p.INVALID_REQUEST),
    (b'{"id": "", "command": "status"}', p.INVALID_REQUEST),
    (b'{"id": 1, "command": "status", "extra": 1}', p.INVALID_REQUEST),
    (b'{"id": 1, "command": 3}', p.INVALID_REQUEST),
    (b'{"id": 1, "command": "fly"}', p.UNKNOWN_COMMAND),
    (b'{"id": 1, "command": "climb_to"}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "climb_to", "args": []}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "climb_to", "args": {"height": "2"}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "climb_to", "args": {"height": true}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "climb_to", "args": {"height": 0}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "climb_to", "args": {"height": -1}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "climb_to", "args": {"height": 1e400}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "climb_to", "args": {"height": 101}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "climb_to", "args": {"height": 1, "speed": 2}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "set_gait", "args": {"gait": "gallop"}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "set_gait", "args": {"gait": "walk", "speed": 0}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "subscribe", "args": {"streams": []}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "subscribe", "args": {"streams": ["video"]}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "inspections", "args": {"last": 2.5}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "inspections", "args": {"last": 0}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "auth", "args": {"token": 5}}', p.INVALID_ARGS),
    (b'{"id": 1, "command": "status", "args": {"x": 1}}', p.INVALID_ARGS),
])
def test_bad_requests_get_their_error_code(line, code):
    with pytest.raises(p.ProtocolError) as e:
        p.parse_request(line)
    assert e.value.code == code, e.value.message
    assert e.value.message


def test_error_echoes_id_when_readable():
    with pytest.raises(p.ProtocolError) as e:
        p.parse_request(b'{"id": "abc", "command": "climb_to", "args": {"height": -3}}')
    assert e.value.id == 'abc'
    line = p.encode_error(e.value.id, e.value.code, e.value.message)
    assert json.loads(line) == {'id': 'abc', 'error': {'code': 'invalid_args', 'message': e.value.message}}


def test_allowed_limits_commands():
    with pytest.raises(p.ProtocolError) as e:
        p.parse_request(req(id=1, command='auth', args={'token': 'x'}), allowed=p.MISSION_COMMANDS)
    assert e.value.code == p.UNKNOWN_COMMAND
    assert p.parse_request(req(id=1, command='stop'), allowed=p.MISSION_COMMANDS).command == 'stop'


def test_encoders_make_one_json_line_without_nan():
    line = p.encode_result(1, {'v': float('nan'), 't': (1, 2)})
    assert line.endswith(b'\n') and line.count(b'\n') == 1
    assert json.loads(line) == {'id': 1, 'result': {'v': None, 't': [1, 2]}}
    assert json.loads(p.encode_push('telemetry', {'a': float('inf')})) == {'stream': 'telemetry', 'data': {'a': None}}


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=2048))
def test_fuzz_random_bytes_only_protocol_errors(data):
    try:
        r = p.parse_request(data)
    except p.ProtocolError as e:
        assert e.code in (p.PARSE_ERROR, p.INVALID_REQUEST, p.UNKNOWN_COMMAND, p.INVALID_ARGS, p.LINE_TOO_LONG)
        json.loads(p.encode_error(e.id, e.code, e.message))
    else:
        assert r.command in p.COMMANDS


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=20),
    lambda kids: st.lists(kids, max_size=5) | st.dictionaries(st.text(max_size=10), kids, max_size=5),
    max_leaves=20)
commands = st.sampled_from(list(p.COMMANDS) + ['', 'fly', 'STOP'])
arg_names = st.sampled_from(['height', 'speed', 'gait', 'streams', 'last', 'token', 'x'])


@settings(max_examples=600, deadline=None)
@given(st.one_of(json_values, st.fixed_dictionaries(
    {'id': st.one_of(st.integers(), st.text(max_size=200), st.booleans(), st.none()),
     'command': st.one_of(commands, json_values)},
    optional={'args': st.one_of(st.dictionaries(arg_names, json_values, max_size=3), json_values)})))
def test_fuzz_random_json_validated_or_refused(obj):
    line = json.dumps(obj).encode()
    try:
        r = p.parse_request(line)
    except p.ProtocolError as e:
        assert e.code in (p.PARSE_ERROR, p.INVALID_REQUEST, p.UNKNOWN_COMMAND, p.INVALID_ARGS, p.LINE_TOO_LONG)
        return
    # accepted: everything matches the schema exactly
    spec = p.COMMANDS[r.command].args
    assert set(r.args) <= set(spec)
    for name, a in spec.items():
        if a.required:
            assert name in r.args
        if name in r.args and a.kind == 'number':
            v = r.args[name]
            assert isinstance(v, float) and a.min <= v <= a.max
            assert not (a.min_exclusive and v == a.min)
        if name in r.args and a.kind == 'enum':
            assert r.args[name] in a.choices


def test_parse_batch_object_or_array_each_validated():
    one = p.parse_batch('{"id": 1, "command": "stop"}', allowed=p.MISSION_COMMANDS)
    assert [r.command for r in one] == ['stop']
    mixed = p.parse_batch('[{"id": 1, "command": "hold"}, {"id": 2, "command": "climb_to", "args": {"height": -1}},'
                          ' 5, {"id": 3, "command": "auth", "args": {"token": "x"}}]', allowed=p.MISSION_COMMANDS)
    assert isinstance(mixed[0], p.Request)
    assert [e.code for e in mixed[1:]] == [p.INVALID_ARGS, p.INVALID_REQUEST, p.UNKNOWN_COMMAND]
    assert mixed[1].id == 2
    bad = p.parse_batch('[{"id": 1,', allowed=p.MISSION_COMMANDS)
    assert len(bad) == 1 and bad[0].code == p.PARSE_ERROR
    assert p.parse_batch('[' + ','.join(['{"id": 1, "command": "stop"}'] * 2000) + ']')[0].code == p.INVALID_REQUEST


def test_reset_takes_an_optional_height():
    from kamanbare_mission.protocol import validate_args
    assert validate_args('reset', {}) == {}
    assert validate_args('reset', {'height': 0}) == {'height': 0.0}
    for bad in ({'height': -0.1}, {'height': 'low'}, {'height': 101}):
        with pytest.raises(ValueError):
            validate_args('reset', bad)
