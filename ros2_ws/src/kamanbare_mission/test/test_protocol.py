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


BIG = '1' + '0' * 400          # a 400-digit integer


@pytest.mark.parametrize('args, what', [
    ({'height': BIG}, 'height'),
    ({'height': '-' + BIG}, 'height'),
    ({'height': BIG + '.5'}, 'height'),
    ({'height': '1e400'}, 'finite'),
    ({'height': '-1e400'}, 'finite'),
    ({'height': '0.' + '0' * 400 + '1'}, 'height'),
])
def test_big_and_long_numbers_refused_with_reason_and_id(args, what):
    body = ', '.join(f'"{k}": {v}' for k, v in args.items())
    line = f'{{"id": 9, "command": "climb_to", "args": {{{body}}}}}'
    with pytest.raises(p.ProtocolError) as e:
        p.parse_request(line)
    assert (e.value.code, e.value.id) == (p.INVALID_ARGS, 9) and what in e.value.message
    # the same request in a batch next to a stop: the stop still goes through
    out = p.parse_batch(f'[{{"id": 1, "command": "stop"}}, {line}]', allowed=p.MISSION_COMMANDS)
    assert out[0].command == 'stop' and out[1].code == p.INVALID_ARGS and out[1].id == 9


@pytest.mark.parametrize('line, code', [
    ('{"id": %s, "command": "stop"}' % BIG, p.INVALID_REQUEST),
    ('{"id": 1, "command": "inspections", "args": {"last": %s}}' % BIG, p.INVALID_ARGS),
    ('{"id": 1, "command": "inspections", "args": {"last": 12345678901234567890123}}', p.INVALID_ARGS),
    ('{"id": 1, "command": "inspections", "args": {"last": -%s}}' % BIG, p.INVALID_ARGS),
    ('{"id": 1, "command": "climb_to", "args": {"height": Infinity}}', p.PARSE_ERROR),
    ('{"id": 1, "command": "climb_to", "args": {"height": -Infinity}}', p.PARSE_ERROR),
    ('{"id": 1, "command": "climb_to", "args": {"height": NaN}}', p.PARSE_ERROR),
    ('{"id": 1, "command": "status", "args": {"x": %s}}' % ('[' * 20 + ']' * 20), p.PARSE_ERROR),
    ('{"id": 1, "command": "status", "args": %s}' % ('{"a":' * 30 + '1' + '}' * 30), p.PARSE_ERROR),
    ('[' * 5000 + ']' * 5000, p.PARSE_ERROR),
    ('9' * 5000, p.INVALID_REQUEST),
])
def test_hostile_numbers_and_nesting_refused(line, code):
    with pytest.raises(p.ProtocolError) as e:
        p.parse_request(line)
    assert e.value.code == code and e.value.message
    out = p.parse_batch(line, allowed=p.MISSION_COMMANDS)
    assert all(isinstance(x, p.ProtocolError) and x.message for x in out)


def test_python_callers_with_huge_ints_get_value_errors():
    """validate_args is also called with Python values: a huge int is a ValueError, not OverflowError."""
    for value in (10 ** 400, -10 ** 400, 10 ** 30):
        with pytest.raises(ValueError, match='height'):
            p.validate_args('climb_to', {'height': value})
        with pytest.raises(ValueError, match='last'):
            p.validate_args('inspections', {'last': value})


def test_oversized_batches_refused_whole_and_cheaply():
    """A flood of 30 batches of 1,000 'hold' requests: each is refused as a whole, nothing is run."""
    import time
    flood = '[' + ','.join(f'{{"id": {i}, "command": "hold"}}' for i in range(1000)) + ']'
    run = 0
    t0 = time.perf_counter()
    for _ in range(30):
        out = p.parse_batch(flood, allowed=p.MISSION_COMMANDS)
        assert len(out) == 1 and out[0].code == p.INVALID_REQUEST
        assert f'at most {p.MAX_BATCH_ITEMS}' in out[0].message
        run += sum(isinstance(x, p.Request) for x in out)
    assert run == 0
    spent = time.perf_counter() - t0                  # reported, not asserted (machine load)
    # the limit itself is accepted; a batch above MAX_BATCH_BYTES is refused before it is decoded
    ok = '[' + ','.join(['{"id": 1, "command": "hold"}'] * p.MAX_BATCH_ITEMS) + ']'
    assert all(isinstance(x, p.Request) for x in p.parse_batch(ok, allowed=p.MISSION_COMMANDS))
    huge = '[' + ' ' * p.MAX_BATCH_BYTES + ']'
    out = p.parse_batch(huge)
    assert len(out) == 1 and 'longer than' in out[0].message
    assert p.parse_batch(b'\xff[]')[0].code == p.PARSE_ERROR
    print(f'\nprotocol flood: 30 batches x 1000 requests refused whole in {spent * 1e3:.0f} ms of parsing, '
          f'requests run 0, limit {p.MAX_BATCH_ITEMS}')


def _hostile_corpus(rng, n):
    """Seeded hostile inputs: valid requests mutated with big numbers, NaN, nesting, junk, truncation."""
    bases = [
        '{"id": 1, "command": "climb_to", "args": {"height": 2.5}}',
        '{"id": "a", "command": "set_gait", "args": {"gait": "trot", "speed": 0.1}}',
        '{"id": 3, "command": "inspections", "args": {"last": 5}}',
        '{"id": 4, "command": "subscribe", "args": {"streams": ["telemetry"]}}',
        '{"id": 5, "command": "stop"}',
    ]
    atoms = [BIG, '-' + BIG, '1e400', '-1e400', 'NaN', 'Infinity', '-Infinity', '1e-400', '9' * 4400,
             '[' * 40 + ']' * 40, '{"a":' * 12 + '0' + '}' * 12, '"\\ud800"', '"' + 'x' * 70000 + '"',
             'true', 'null', '[]', '{}', '0.' + '0' * 300 + '1', '2e308', '-0', '1' * 33]
    for _ in range(n):
        s = rng.choice(bases)
        op = rng.randrange(5)
        if op == 0:                       # replace a number with a hostile atom
            s = s.replace(rng.choice(['2.5', '0.1', '5}', '1,', '3,', '4,']), rng.choice(atoms) + ' ', 1)
        elif op == 1:                     # truncate
            s = s[:rng.randrange(len(s))]
        elif op == 2:                     # insert an atom anywhere
            i = rng.randrange(len(s))
            s = s[:i] + rng.choice(atoms) + s[i:]
        elif op == 3:                     # a batch of mixed requests
            s = '[' + ','.join(rng.choice(bases + atoms) for _ in range(rng.randrange(1, 80))) + ']'
        else:                             # flip a character
            i = rng.randrange(len(s))
            s = s[:i] + chr(rng.randrange(1, 0x3000)) + s[i + 1:]
        yield s


def test_seeded_hostile_corpus_counts():
    import random
    rng = random.Random(15)
    tried = refused = accepted = crashes = 0
    for s in _hostile_corpus(rng, 3000):
        tried += 1
        for fn in (lambda s=s: [p.parse_request(s)], lambda s=s: p.parse_batch(s, allowed=p.MISSION_COMMANDS)):
            try:
                out = fn()
            except p.ProtocolError as e:
                assert e.message
                refused += 1
                continue
            except Exception:  # noqa: BLE001 - counted, and the test fails on any
                crashes += 1
                continue
            for x in out:
                if isinstance(x, p.ProtocolError):
                    assert x.code and x.message
                    json.loads(p.encode_error(x.id, x.code, x.message))   # the refusal can always be sent
                    refused += 1
                else:
                    accepted += 1
    print(f'\nprotocol hostile corpus: {tried} bad inputs tried (parse_request and parse_batch), '
          f'{refused} refusals, {accepted} valid requests inside them, crashes {crashes}')
    assert crashes == 0 and tried == 3000


hostile_numbers = st.one_of(
    st.integers(min_value=-10 ** 500, max_value=10 ** 500).map(str),
    st.sampled_from(['NaN', 'Infinity', '-Infinity', '1e400', '-1e999', '1e-400']),
    st.floats().map(lambda f: json.dumps(f)),
    st.integers(min_value=1, max_value=60).map(lambda d: '[' * d + '0' + ']' * d),
)


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(['height', 'speed', 'last', 'x']), hostile_numbers,
       st.sampled_from(['climb_to', 'descend', 'set_gait', 'inspections', 'stop']),
       st.integers(min_value=1, max_value=3))
def test_fuzz_hostile_numbers_refused_per_request(arg, number, command, copies):
    one = f'{{"id": 7, "command": "{command}", "args": {{"{arg}": {number}}}}}'
    batch = '[' + ','.join([one] * copies + ['{"id": 8, "command": "stop"}']) + ']'
    try:
        r = p.parse_request(one)
    except p.ProtocolError as e:
        assert e.code in (p.PARSE_ERROR, p.INVALID_ARGS, p.UNKNOWN_COMMAND, p.INVALID_REQUEST) and e.message
    else:
        assert r.id == 7
    out = p.parse_batch(batch, allowed=p.MISSION_COMMANDS)
    assert all(isinstance(x, (p.Request, p.ProtocolError)) for x in out)
    if len(out) > 1:                      # the batch could be read: every item answered, the stop kept
        assert len(out) == copies + 1 and isinstance(out[-1], p.Request) and out[-1].command == 'stop'


@settings(max_examples=300, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.integers(min_value=-10 ** 400, max_value=10 ** 400) |
                    st.floats() | st.text(max_size=10),
                    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
                    max_leaves=40),
       st.sampled_from(list(p.COMMANDS)))
def test_fuzz_python_values_through_validate_args(value, command):
    """Decoded values of any shape (NaN, huge ints, nesting) into every command: ValueError or normalised."""
    for args in ({name: value for name in p.COMMANDS[command].args}, value):
        try:
            out = p.validate_args(command, args)
        except ValueError as e:
            assert str(e)
        else:
            assert set(out) <= set(p.COMMANDS[command].args)


def test_reset_takes_an_optional_height():
    from kamanbare_mission.protocol import validate_args
    assert validate_args('reset', {}) == {}
    assert validate_args('reset', {'height': 0}) == {'height': 0.0}
    for bad in ({'height': -0.1}, {'height': 'low'}, {'height': 101}):
        with pytest.raises(ValueError):
            validate_args('reset', bad)


def test_stop_and_hold_jump_the_queue_and_supersede_the_work_before_them():
    reqs = p.parse_batch('[{"id":1,"command":"climb_to","args":{"height":1}},{"id":2,"command":"inspect"},'
                         '{"id":3,"command":"stop"},"junk",{"id":5,"command":"hold"},{"id":6,"command":"descend"}]',
                         allowed=p.MISSION_COMMANDS)
    order, superseded = p.queue_plan(reqs)
    assert order == [2, 4, 3, 5] and superseded == {0, 1}
    assert p.queue_plan(reqs[:2]) == ([0, 1], set())
