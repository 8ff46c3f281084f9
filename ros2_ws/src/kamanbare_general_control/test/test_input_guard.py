"""InputGuard: rejections counted per source, logged rate-limited, callback errors contained (no ROS)."""

from types import SimpleNamespace

from kamanbare_general_control.input_guard import InputGuard, oversized


def test_counts_and_rate_limited_log():
    now = [0.0]
    lines = []
    g = InputGuard('n', log=lines.append, clock=lambda: now[0], log_period=5.0)
    for _ in range(1000):
        g.reject('topic battery', 'voltage -5 V not plausible')
    assert g.counts == {'topic battery': 1000} and len(lines) == 1
    now[0] = 6.0
    g.reject('topic battery', 'voltage -5 V not plausible')
    g.reject('topic imu', 'not finite')
    assert len(lines) == 3 and '1000 since the last report, 1001 in all' in lines[1]
    level, message, values = g.status()
    assert level == 1 and values['rejected.topic battery'] == '1001' and values['rejected_total'] == '1002'
    assert g.status()[0] == 0, 'nothing new since the last report: OK'


def test_wrapped_callbacks_never_raise():
    g = InputGuard('n')

    def boom(msg):
        raise OverflowError('int too large')
    assert g.wrap('topic x', boom)(object()) is None
    assert g.counts == {'callback topic x': 1} and 'OverflowError' in g.last['callback topic x']

    def bad_service(request, response):
        raise KeyError('j11')
    resp = SimpleNamespace(success=True, message='')
    assert g.wrap('service s', bad_service, 'service')(object(), resp) is resp
    assert resp.success is False and 'KeyError' in resp.message
    assert g.wrap('timer t', lambda: 1 / 0, 'timer')() is None and g.total == 3


def test_oversized():
    assert oversized(SimpleNamespace(name=['a'] * 16, position=[0.0] * 16)) is None
    assert 'position' in oversized(SimpleNamespace(name=['a'] * 16, position=[0.0] * 100_000))
