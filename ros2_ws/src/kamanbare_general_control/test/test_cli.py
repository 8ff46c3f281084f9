"""kamanbare-cpg, run as the installed console script."""

import csv
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[4]
CPG = ROOT / 'ros2_ws' / 'install' / 'kamanbare_general_control' / 'lib' / 'kamanbare_general_control' / 'kamanbare-cpg'


def run(*args):
    if not CPG.exists():
        pytest.fail(f'{CPG} missing: run scripts/setup')
    return subprocess.run([str(CPG), *args], capture_output=True, text=True, timeout=120)


def test_csv_plot_and_summary(tmp_path):
    out_csv, out_png = tmp_path / 'run.csv', tmp_path / 'run.png'
    p = run('--preset', 'paper-initial', '--duration', '6', '--dt', '0.002', '--csv', str(out_csv),
            '--plot', str(out_png))
    assert p.returncode == 0, p.stderr
    assert 'period' in p.stdout and 'phase lag' in p.stdout and 'transient time' in p.stdout
    rows = list(csv.reader(out_csv.open()))
    assert rows[0] == ['t', 'H1', 'H2', 'H3', 'H4'] + [f'u{i}' for i in range(1, 9)] + [f'v{i}' for i in range(1, 9)]
    assert len(rows) == 1 + 3001
    assert float(rows[-1][0]) == pytest.approx(6.0)
    assert out_png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('args, message', [
    (['--dt', '-1'], 'must be a positive number'),
    (['--preset', 'nope'], 'invalid choice'),
    (['--gait', 'gallop'], 'invalid choice'),
    (['--duration', 'x'], 'is not a number'),
])
def test_bad_arguments(args, message):
    p = run(*args)
    assert p.returncode == 2
    assert message in p.stderr


def test_warning_when_parameters_cannot_oscillate():
    p = run('--a', '6', '--duration', '5')  # a > 1 + b: one neuron stays on
    assert p.returncode == 0
    assert 'too strong' in p.stderr
    assert 'did not oscillate' in p.stderr


def test_missing_output_directory_is_a_clear_error(tmp_path):
    p = run('--duration', '2', '--csv', str(tmp_path / 'no' / 'such' / 'dir.csv'))
    assert p.returncode == 1
    assert 'error' in p.stderr and 'Traceback' not in p.stderr
