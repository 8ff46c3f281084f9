"""The base-station protocol: newline-delimited JSON, parsed and validated without ROS.

Every request is one line ``{"id": ..., "command": "...", "args": {...}}``; every reply echoes the
id with ``"result"`` or ``"error": {"code", "message"}``. The full description is PROTOCOL.md in
this package; this module is its single implementation, used by the Communication node (for the
TCP clients) and by Mission Control (for its ``mission/command`` topic), so nothing reaches the
state machine without passing :func:`parse_request`.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
from typing import Any

from kamanbare_description.names import GAIT_NAMES

MAX_LINE_BYTES = 64 * 1024          # a request line longer than this (without the newline) is refused
MAX_BATCH_ITEMS = 64                # a mission/command array with more requests is refused as a whole
MAX_BATCH_BYTES = 256 * 1024        # a mission/command message longer than this is refused as a whole
MAX_NUMBER_CHARS = 32               # a JSON number literal longer than this is refused (no big-integer work)
MAX_DEPTH = 8                       # nesting deeper than this (objects/arrays) is refused
MAX_ID_CHARS = 128
MAX_ID_INT = 2 ** 53                # ids must survive a round trip through any JSON implementation
MAX_HEIGHT_M = 100.0                # absolute sanity bound; Mission Control has its own max_height_m
MAX_SPEED_MPS = 0.5
GAITS = GAIT_NAMES   # General Control's gait parameter (kamanbare_description.names)
STREAMS = ('telemetry', 'inspection', 'goals')

# error codes (PROTOCOL.md lists what each means and whether the connection stays open)
PARSE_ERROR = 'parse_error'
INVALID_REQUEST = 'invalid_request'
UNKNOWN_COMMAND = 'unknown_command'
INVALID_ARGS = 'invalid_args'
UNAUTHENTICATED = 'unauthenticated'
UNAUTHORIZED = 'unauthorized'
LINE_TOO_LONG = 'line_too_long'
TOO_MANY_CLIENTS = 'too_many_clients'
IDLE_TIMEOUT = 'idle_timeout'
REFUSED = 'refused'
UNAVAILABLE = 'unavailable'
TIMEOUT = 'timeout'
INTERNAL = 'internal'


class ProtocolError(Exception):
    """A request that cannot be served; ``id`` is the request's id when it could be read."""

    def __init__(self, code: str, message: str, id: Any = None):
        super().__init__(message)
        self.code, self.message, self.id = code, message, id


@dataclass(frozen=True)
class Arg:
    kind: str                      # 'number', 'int', 'str', 'enum', 'enum_list'
    required: bool = False
    default: Any = None
    min: float | None = None
    max: float | None = None
    min_exclusive: bool = False
    choices: tuple = ()
    max_len: int = 1024


@dataclass(frozen=True)
class Command:
    target: str                    # 'local' (Communication answers) or 'mission' (Mission Control)
    args: dict
    help: str


COMMANDS: dict[str, Command] = {
    'auth': Command('local', {'token': Arg('str', required=True, max_len=1024)},
                    'authenticate the connection; must be the first request'),
    'ping': Command('local', {}, 'liveness check'),
    'status': Command('local', {}, "Mission Control's latest status"),
    'inspections': Command('local', {'last': Arg('int', default=20, min=1, max=1000)},
                           'the most recent inspection samples'),
    'subscribe': Command('local', {'streams': Arg('enum_list', required=True, choices=STREAMS)},
                         'push the named streams as JSON lines'),
    'unsubscribe': Command('local', {'streams': Arg('enum_list', default=STREAMS, choices=STREAMS)},
                           'stop pushing the named streams (default: all)'),
    'climb_to': Command('mission', {'height': Arg('number', required=True, min=0.0, max=MAX_HEIGHT_M,
                                                  min_exclusive=True)},
                        'climb until the estimated height reaches height [m]'),
    'descend': Command('mission', {'height': Arg('number', default=0.0, min=0.0, max=MAX_HEIGHT_M)},
                       'descend to height [m] (default 0: the ground)'),
    'hold': Command('mission', {}, 'stop the mission where it is, claws closed'),
    'mount': Command('mission', {}, 'from standing on the ground in front of the trunk or wall, get onto it'),
    'dismount': Command('mission', {}, 'at the bottom of the surface, step back onto the ground'),
    'inspect': Command('mission', {}, 'take an environmental sample now (robot standing)'),
    'stop': Command('mission', {}, 'stand still, all claws closed; allowed in every state'),
    'reset': Command('mission', {'height': Arg('number', min=0.0, max=MAX_HEIGHT_M)},
                     'leave the fault state once its cause is gone; height [m]: restart the height estimate '
                     'there (needed after a fall)'),
    'set_gait': Command('mission', {'gait': Arg('enum', required=True, choices=GAITS),
                                    'speed': Arg('number', min=0.0, max=MAX_SPEED_MPS, min_exclusive=True)},
                        'choose the gait and the climbing speed [m/s]'),
}
MISSION_COMMANDS = tuple(n for n, c in COMMANDS.items() if c.target == 'mission')


@dataclass(frozen=True)
class Request:
    id: Any
    command: str
    args: dict


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class LongNumber:
    """A JSON number literal longer than MAX_NUMBER_CHARS: kept as its length, never converted.

    Refused wherever a value is checked (an id, an argument), so the request is answered with its
    id and a reason, and no big-integer arithmetic or OverflowError can happen.
    """

    __slots__ = ('chars',)

    def __init__(self, chars: int):
        self.chars = chars

    def __repr__(self):
        return f'<number literal of {self.chars} characters>'


def _fmt(v) -> str:
    """A number for a message; never raises."""
    try:
        return f'{float(v):g}'
    except (OverflowError, ValueError, TypeError):
        return 'an unrepresentable number'


def _check_arg(name: str, spec: Arg, value):
    if spec.kind in ('number', 'int'):
        if isinstance(value, LongNumber):
            raise ValueError(f"argument '{name}' is out of range: a number literal of {value.chars} characters")
        if not _is_number(value):
            raise ValueError(f"argument '{name}' must be a number")
        if spec.kind == 'int' and not isinstance(value, int):
            raise ValueError(f"argument '{name}' must be an integer")
        try:
            as_float = float(value)
        except OverflowError:                       # an integer beyond the float range
            raise ValueError(f"argument '{name}' is out of range: {_fmt(value)}") from None
        if not math.isfinite(as_float):
            raise ValueError(f"argument '{name}' must be finite")
        value = as_float if spec.kind == 'number' else value
        if spec.min is not None and (as_float < spec.min or (spec.min_exclusive and as_float == spec.min)):
            op = '>' if spec.min_exclusive else '>='
            raise ValueError(f"argument '{name}' must be {op} {spec.min:g}, got {_fmt(value)}")
        if spec.max is not None and as_float > spec.max:
            raise ValueError(f"argument '{name}' must be <= {spec.max:g}, got {_fmt(value)}")
        return value
    if spec.kind == 'str':
        if not isinstance(value, str):
            raise ValueError(f"argument '{name}' must be a string")
        if len(value) > spec.max_len:
            raise ValueError(f"argument '{name}' is longer than {spec.max_len} characters")
        return value
    if spec.kind == 'enum':
        if not isinstance(value, str) or value not in spec.choices:
            raise ValueError(f"argument '{name}' must be one of {list(spec.choices)}")
        return value
    if spec.kind == 'enum_list':
        if not isinstance(value, list) or not value:
            raise ValueError(f"argument '{name}' must be a non-empty list of {list(spec.choices)}")
        for v in value:
            if not isinstance(v, str) or v not in spec.choices:
                raise ValueError(f"argument '{name}' items must be among {list(spec.choices)}")
        return tuple(dict.fromkeys(value))
    raise AssertionError(spec.kind)


def validate_args(command: str, args) -> dict:
    """Check ``args`` against the command's schema; return them normalised with defaults filled in.

    Raises ValueError with a message meant for the client.
    """
    spec = COMMANDS[command].args
    if not isinstance(args, dict):
        raise ValueError("'args' must be an object")
    unknown = sorted(set(args) - set(spec))
    if unknown:
        raise ValueError(f"unknown argument(s) for '{command}': {', '.join(map(repr, unknown[:5]))}")
    out = {}
    for name, arg in spec.items():
        if name in args:
            out[name] = _check_arg(name, arg, args[name])
        elif arg.required:
            raise ValueError(f"'{command}' needs argument '{name}'")
        elif arg.default is not None:
            out[name] = arg.default
    return out


def _reject_constant(name):
    raise ValueError(f'{name} is not valid JSON')


def _valid_id(v) -> bool:
    if isinstance(v, bool):
        return False
    if isinstance(v, int):
        return abs(v) <= MAX_ID_INT
    return isinstance(v, str) and 0 < len(v) <= MAX_ID_CHARS


def _depth_ok(obj, limit: int = MAX_DEPTH) -> bool:
    """Whether ``obj`` nests at most ``limit`` containers deep (iterative: no recursion to exhaust)."""
    stack = [(obj, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, (dict, list)):
            if d > limit:
                return False
            stack.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return True


def _number_hook(kind):
    def hook(text: str):
        if len(text) > MAX_NUMBER_CHARS:
            return LongNumber(len(text))
        return kind(text)
    return hook


def _loads(text: str):
    """json.loads with the protocol's limits: no NaN/Infinity, bounded depth, long numbers kept as LongNumber.

    Raises ProtocolError(PARSE_ERROR); never anything else.
    """
    try:
        obj = json.loads(text, parse_constant=_reject_constant, parse_int=_number_hook(int),
                         parse_float=_number_hook(float))
    except (ValueError, RecursionError, OverflowError, MemoryError) as e:
        raise ProtocolError(PARSE_ERROR, f'invalid JSON: {str(e)[:200]}') from None
    if not _depth_ok(obj):
        raise ProtocolError(PARSE_ERROR, f'nesting deeper than {MAX_DEPTH} levels')
    return obj


def parse_request(line: bytes | str, allowed: tuple | None = None) -> Request:
    """Parse and validate one request line (without its newline).

    ``allowed`` limits the command names (Mission Control accepts only MISSION_COMMANDS).
    Raises ProtocolError; never anything else, whatever the input.
    """
    if isinstance(line, str):
        line = line.encode('utf-8', 'surrogatepass')
    if len(line) > MAX_LINE_BYTES:
        raise ProtocolError(LINE_TOO_LONG, f'request longer than {MAX_LINE_BYTES} bytes')
    try:
        text = line.decode('utf-8')
    except UnicodeDecodeError:
        raise ProtocolError(PARSE_ERROR, 'request is not valid UTF-8') from None
    return _parse_checked(_loads(text), allowed)


def parse_batch(text: str | bytes, allowed: tuple | None = None, max_items: int = MAX_BATCH_ITEMS) -> list:
    """Mission Control's ``mission/command`` input: one request object or a JSON array of them.

    Returns a list with, per request, a Request or the ProtocolError it raised; a batch that cannot
    be read (not UTF-8, not JSON, longer than MAX_BATCH_BYTES, more than ``max_items`` requests)
    gives a single ProtocolError. Never raises, whatever the input: a refused oversized batch
    costs no more than reading it, so a flood of them cannot delay a ``stop`` for long.
    """
    try:
        if isinstance(text, str):
            text = text.encode('utf-8', 'surrogatepass')
        if len(text) > MAX_BATCH_BYTES:
            return [ProtocolError(INVALID_REQUEST, f'batch longer than {MAX_BATCH_BYTES} bytes; nothing done')]
        try:
            decoded = text.decode('utf-8')
        except UnicodeDecodeError:
            return [ProtocolError(PARSE_ERROR, 'batch is not valid UTF-8')]
        obj = json.loads(decoded, parse_constant=_reject_constant, parse_int=_number_hook(int),
                         parse_float=_number_hook(float))
    except (ValueError, RecursionError, OverflowError, MemoryError) as e:
        return [ProtocolError(PARSE_ERROR, f'invalid JSON: {str(e)[:200]}')]
    items = obj if isinstance(obj, list) else [obj]
    if len(items) > max_items:
        return [ProtocolError(INVALID_REQUEST, f'batch of {len(items)} requests (at most {max_items}); nothing done')]
    out = []
    for item in items:
        try:
            if not _depth_ok(item):
                raise ProtocolError(PARSE_ERROR, f'nesting deeper than {MAX_DEPTH} levels',
                                    _readable_id(item))
            out.append(_parse_checked(item, allowed))
        except ProtocolError as e:
            out.append(e)
    return out


PRIORITY_COMMANDS = ('stop', 'hold')
SUPERSEDED_COMMANDS = ('climb_to', 'descend', 'inspect', 'set_gait')


def queue_plan(requests) -> tuple:
    """How Mission Control runs the requests queued at one moment (in arrival order; Requests and
    ProtocolErrors): ``(order, superseded)``. ``stop`` and ``hold`` jump the queue: they run first, in
    their order, and the work queued *before* the last of them (climb_to, descend, inspect, set_gait)
    is superseded (refused with that reason: a stop must not be followed by the motion it was sent to
    end); the rest runs after them in arrival order. Replies keep the requests' order."""
    cmd = [getattr(r, 'command', None) for r in requests]
    first = [i for i, c in enumerate(cmd) if c in PRIORITY_COMMANDS]
    if not first:
        return list(range(len(requests))), set()
    superseded = {i for i in range(first[-1]) if cmd[i] in SUPERSEDED_COMMANDS}
    taken = set(first) | superseded
    return first + [i for i in range(len(requests)) if i not in taken], superseded


def _readable_id(obj):
    rid = obj.get('id') if isinstance(obj, dict) else None
    return rid if _valid_id(rid) else None


def _parse_checked(obj, allowed):
    """parse_object with a last line of defence: an unforeseen exception is a refusal, not a crash."""
    try:
        return parse_object(obj, allowed)
    except ProtocolError:
        raise
    except Exception as e:  # noqa: BLE001 - the contract is "ProtocolError, never anything else"
        raise ProtocolError(INVALID_REQUEST, f'request could not be validated ({type(e).__name__})',
                            _readable_id(obj)) from None


def parse_object(obj, allowed: tuple | None = None) -> Request:
    """Validate an already decoded request (see parse_request)."""
    if not isinstance(obj, dict):
        raise ProtocolError(INVALID_REQUEST, 'a request must be a JSON object')
    rid = obj.get('id')
    if not _valid_id(rid):
        raise ProtocolError(INVALID_REQUEST, f"'id' must be a non-empty string of at most {MAX_ID_CHARS} "
                            f'characters or an integer of magnitude <= 2^53')
    extra = sorted(set(obj) - {'id', 'command', 'args'}, key=str)
    if extra:
        raise ProtocolError(INVALID_REQUEST, f"unknown request field(s): {', '.join(map(repr, extra[:5]))}", rid)
    command = obj.get('command')
    if not isinstance(command, str):
        raise ProtocolError(INVALID_REQUEST, "'command' must be a string", rid)
    if command not in COMMANDS or (allowed is not None and command not in allowed):
        raise ProtocolError(UNKNOWN_COMMAND, f'unknown command {command[:64]!r}', rid)
    try:
        args = validate_args(command, obj.get('args', {}))
    except ValueError as e:
        raise ProtocolError(INVALID_ARGS, str(e), rid) from None
    return Request(rid, command, args)


def sanitize(value):
    """Make a value JSON-safe: non-finite floats become null, tuples lists, keys strings."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): sanitize(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [sanitize(v) for v in value]
    return value


def _line(obj) -> bytes:
    return json.dumps(sanitize(obj), separators=(',', ':'), allow_nan=False).encode() + b'\n'


def encode_result(rid, result) -> bytes:
    return _line({'id': rid, 'result': result})


def encode_error(rid, code: str, message: str) -> bytes:
    return _line({'id': rid, 'error': {'code': code, 'message': message}})


def encode_push(stream: str, data) -> bytes:
    return _line({'stream': stream, 'data': data})


def encode_request(rid, command: str, args: dict | None = None) -> bytes:
    return _line({'id': rid, 'command': command, 'args': args or {}})


def reply_object(rid, result=None, error: tuple | None = None) -> dict:
    if error is not None:
        return {'id': rid, 'error': {'code': error[0], 'message': error[1]}}
    return {'id': rid, 'result': result}
