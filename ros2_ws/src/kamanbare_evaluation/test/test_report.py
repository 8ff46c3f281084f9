"""The report on a bag with malformed messages: written from the good ones, the bad ones named."""

import numpy as np
from rosbags.typesys import Stores, get_typestore

from kamanbare_bag import bagformat as bf

TS = get_typestore(Stores.ROS2_JAZZY)
JS = 'sensor_msgs/msg/JointState'


def _js_cdr(t, names, positions):
    c = TS.types
    m = c[JS](header=c['std_msgs/msg/Header'](stamp=c['builtin_interfaces/msg/Time'](sec=int(t), nanosec=0),
                                             frame_id=''),
              name=list(names), position=np.array(positions, dtype=float),
              velocity=np.array([], dtype=float), effort=np.array([], dtype=float))
    return bytes(TS.serialize_cdr(m, JS))


def test_report_on_malformed_messages_skips_and_says_so(tmp_path, capsys):
    """A bag whose joint messages are malformed (a joint missing, NaN, undecodable bytes): the report is
    written from the good ones and names what it skipped, instead of a KeyError."""
    from kamanbare_evaluation import report
    bag = tmp_path / 'bag'
    w = bf.BagWriter(str(bag))
    defs = bf.MsgDefinitions()
    refs = w.add_topic('/kamanbare/joint_references', JS, defs.full_text(JS), [bf.qos_profile()])
    js = w.add_topic('/kamanbare/joint_states', JS, defs.full_text(JS), [bf.qos_profile()])
    names = ['j11', 'j12', 'j13', 'j14']
    bad = 0
    for i in range(40):
        t = 1_000_000_000 + i * 50_000_000
        if i == 7:
            w.write(refs, _js_cdr(i, names[1:], [0.1, 0.2, 0.3]), t)             # j11 missing
            bad += 1
        else:
            w.write(refs, _js_cdr(i, names, [0.1 * i, 0.2, 0.3, 0.4]), t)
        if i == 9:
            w.write(js, b'\x00\x01\x00\x00\xff\xff\xff\x7f', t + 1)                  # does not decode
            bad += 1
        elif i == 11:
            w.write(js, _js_cdr(i, names, [float('nan'), 0.2, 0.3, 0.4]), t + 1)   # not finite
            bad += 1
        elif i == 13:
            w.write(js, _js_cdr(i, names, [0.1, 0.2]), t + 1)                      # lengths differ
            bad += 1
        else:
            w.write(js, _js_cdr(i, names, [0.1 * i, 0.2, 0.3, 0.4]), t + 1)
    w.close()
    out = tmp_path / 'out'
    assert report.main([str(bag), '--out', str(out)]) == 0
    text = capsys.readouterr().out
    assert f'skipped {bad} malformed message(s)' in text and 'j11 missing' in text, text
    assert (out / 'summary.json').is_file()
    # a bag the reader refuses: one line, exit 2
    (bag / 'metadata.yaml').write_bytes(b'\xff')
    assert report.main([str(bag), '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('report: error: ') and 'not UTF-8' in err and err.count('\n') == 1
    print(f'\nreport: {bad} malformed messages in a bag of 80, skipped and named, report written; crashes 0')


