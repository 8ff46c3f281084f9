"""The browser base station in a real browser: Debian's chromium, headless, driven by Selenium.

The runner starts the robot as processes (``scripts/run --scenario wall --web``: sim on the bark
wall, actuators_control, general_control, mission_control, environmental_inspection, communication,
web_station; the mission cut to its climb) and prints the page's address. Hostile clients first
(an oversized frame, invalid JSON, an unknown command, 12 connections waiting for auth, one
authenticated client that never reads, left open); then the browser loads the page from
web_station and: a wrong token is refused on the page; the right one opens the dashboard; a click
on "Climb to" sets a new target through the TCP link (climbing); the CPG plot, the gait diagram
and the claws update during the climb; "Stop" puts Mission Control into ``idle``; "Hold" is then
refused with the reason; "Set gait" changes the speed in the status; "Inspect" adds a row to the
inspection table.

Skipped, with the reason, where chromium, chromedriver or selenium is missing (scripts/setup
installs chromium and chromium-driver when it runs as root). Selenium is pointed at the system
browser and driver and told to stay offline: it never downloads a browser.
``KAMANBARE_SCREENSHOT=docs/figures/web-station.png`` keeps the screenshot taken during the climb
(otherwise it goes to the test's temporary folder).
"""

import os
import pathlib
import re
import shutil
import sys
import time

import pytest

from kamanbare_testing import child_env

NS = '/kamanbare'
TOKEN = 'browser-test-token-7f3a9c'


def chromium():
    for name in ('chromium', 'chromium-browser'):
        if shutil.which(name):
            return shutil.which(name)
    return None


def browser(tmp_path):
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError as e:
        pytest.skip(f'selenium is not installed ({e}); scripts/setup installs requirements.txt')
    binary, driver = chromium(), shutil.which('chromedriver')
    if binary is None or driver is None:
        pytest.skip('no system chromium/chromedriver (Debian: apt-get install chromium chromium-driver; '
                    'scripts/setup does it as root)')
    os.environ['SE_OFFLINE'] = 'true'                  # Selenium Manager must not fetch anything
    opts = Options()
    opts.binary_location = binary
    for arg in ('--headless=new', '--no-sandbox', '--disable-gpu', '--disable-dev-shm-usage',
                '--window-size=1280,1500', f'--user-data-dir={tmp_path / "chromium-profile"}',
                '--no-first-run', '--disable-extensions', '--disable-background-networking'):
        opts.add_argument(arg)
    return webdriver.Chrome(options=opts, service=Service(executable_path=driver))


def wait(predicate, timeout, what, runner=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        if runner is not None:
            assert runner.proc.poll() is None, f'the runner ended (code {runner.proc.returncode}) before {what}'
        time.sleep(0.2)
    raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')


def start_robot(launch, tmp_path):
    """The runner's wall mission with the base station on (scripts/run --scenario wall --web)."""
    import yaml

    from kamanbare_bringup import graph as gr
    # the wall scenario, its mission cut to the climb (with a long time-out): after the page's Stop
    # no later mission step may command the robot while the test goes on
    graph = gr.load_graph(None)
    graph['scenarios']['wall']['mission'] = [
        {'command': 'set_gait', 'args': {'gait': 'walk', 'speed': '{speed}'}},
        {'command': 'climb_to', 'args': {'height': 1.0}, 'until': 'holding', 'timeout': 3000.0}]
    graph_file = tmp_path / 'graph.yaml'
    graph_file.write_text(yaml.safe_dump(graph, sort_keys=False))
    runner = launch([sys.executable, '-m', 'kamanbare_evaluation.runner', '--graph', str(graph_file),
                     '--scenario', 'wall', '--web', '--no-record', '--duration', '0', '--after-mission', '600',
                     '--out', str(tmp_path / 'run')], name='runner', env=child_env(KAMANBARE_TOKEN=TOKEN))
    line = wait(lambda: re.search(r'^\[run\] web base station: (http://127\.0\.0\.1:\d+/)', runner.output(), re.M),
                120, 'the runner to print the page address', runner)
    return runner, line.group(1)


def test_the_page_in_chromium_during_a_climb(launch, tmp_path):
    driver = browser(tmp_path)
    try:
        runner, url = start_robot(launch, tmp_path)
        _run_page(driver, url, tmp_path, runner)
        assert runner.proc.poll() is None, 'the runner ended'
    finally:
        driver.quit()


def hostile_browsers(url):
    """Bad input on the running station: what each got, and a never-reading client left open."""
    import asyncio
    import json

    import websockets
    ws_url = url.replace('http://', 'ws://') + 'ws'

    async def main():
        seen = {}
        for name, data in (('oversized', 'x' * 100_000), ('not JSON', 'not json'),
                           ('unknown command', json.dumps({'id': 1, 'command': 'fly'}))):
            async with websockets.connect(ws_url, max_size=None) as ws:
                await ws.send(data)
                try:
                    seen[name] = json.loads(await asyncio.wait_for(ws.recv(), 10))['error']['code']
                except websockets.ConnectionClosed as e:
                    seen[name] = f'closed {e.rcvd.code}'
        waiting = [await websockets.connect(ws_url) for _ in range(12)]       # beyond max_pending (8)
        dropped = 0
        for ws in waiting:
            try:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 0.5))
                dropped += msg['error']['code'] == 'too_many_clients'
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                pass
            await ws.close()
        seen['12 waiting for auth: told too_many_clients'] = dropped
        sleeper = await websockets.connect(ws_url, max_queue=1)
        await sleeper.send(json.dumps({'id': 1, 'command': 'auth', 'args': {'token': TOKEN}}))
        return seen, sleeper

    loop = asyncio.new_event_loop()
    seen, sleeper = loop.run_until_complete(main())
    return seen, loop, sleeper


def _run_page(driver, url, tmp_path, runner):
    from selenium.webdriver.common.by import By
    js = driver.execute_script
    text = lambda el_id: driver.find_element(By.ID, el_id).text  # noqa: E731

    seen, loop, sleeper = hostile_browsers(url)      # the sleeper stays connected and never reads
    print(f'\nhostile browsers: {seen}')
    assert seen['oversized'] == 'closed 1009' and seen['not JSON'] == 'parse_error'
    assert seen['unknown command'] == 'unknown_command'
    assert seen['12 waiting for auth: told too_many_clients'] >= 4
    driver.get(url)
    assert driver.title == 'Kamanbaré base station'
    # a wrong token is refused (by Communication, through the station), the dashboard stays hidden
    driver.find_element(By.ID, 'token').send_keys('wrong-token-12345')
    driver.find_element(By.ID, 'connect').click()
    wait(lambda: 'unauthorized' in text('login-error'), 30, 'the refusal of the wrong token')
    print(f'\nwrong token: {text("login-error")!r}')
    assert not driver.find_element(By.ID, 'dash').is_displayed()

    driver.find_element(By.ID, 'token').send_keys(TOKEN)
    driver.find_element(By.ID, 'connect').click()
    wait(lambda: driver.find_element(By.ID, 'dash').is_displayed(), 30, 'the dashboard')
    wait(lambda: text('state') not in ('', '?'), 60, "Mission Control's state on the page")
    wait(lambda: int(js("return Number(document.getElementById('cpg').dataset.samples || 0)")) > 20, 120,
         'CPG samples in the plot')
    claws0 = [text(f'claw{k}') for k in range(1, 5)]
    frames0, t0 = js('return window.kamanbare.frames'), time.monotonic()

    # the runner's mission starts the climb; a click on "Climb to" (from climbing, or from holding
    # where the gait stalled) sets the target again, through the TCP link
    wait(lambda: text('state') in ('climbing', 'holding', 'fault'), 240, 'the climb to start', runner)
    if text('state') == 'fault':            # a support search gave up (README open points): leave the fault
        driver.find_element(By.ID, 'cmd-reset').click()
        wait(lambda: 'reset accepted' in text('reply'), 30, 'the reset reply')
    height = driver.find_element(By.ID, 'climb-height')
    height.clear()
    height.send_keys('1.2')
    driver.find_element(By.ID, 'cmd-climb').click()
    wait(lambda: 'climb_to accepted: climbing to 1.2 m' in text('reply'), 30, 'the climb_to reply')
    wait(lambda: text('target') == '1.20', 30, 'the new target in the status')
    assert 'climbing' in js('return window.kamanbare.states')
    samples0 = js('return window.kamanbare.cpgSamples')
    wait(lambda: js('return window.kamanbare.cpgSamples') > samples0 + 400, 240, '8 s of CPG output while climbing')
    frames1, t1 = js('return window.kamanbare.frames'), time.monotonic()
    claws1 = [text(f'claw{k}') for k in range(1, 5)]
    assert claws1 != claws0, (claws0, claws1)          # the claw angles (and letters) moved
    assert int(js("return Number(document.getElementById('gaitplot').dataset.changes || 0)")) > 0
    shot = pathlib.Path(os.environ.get('KAMANBARE_SCREENSHOT') or tmp_path / 'web-station.png')
    shot.parent.mkdir(parents=True, exist_ok=True)
    driver.save_screenshot(str(shot))
    print(f'page: {frames1 - frames0} live frames in {t1 - t0:.1f} s ({(frames1 - frames0) / (t1 - t0):.1f}/s), '
          f'{js("return window.kamanbare.cpgSamples")} CPG samples; claws {claws0} -> {claws1}; '
          f'state {text("state")}, height {text("height")} m, truth {text("truth")} m; screenshot {shot}')

    # a click on Stop ends the climb; a command that does not fit the state is refused with the reason;
    # gait and speed; a sample standing still. (A support search of the climbing controller that
    # gives up can still put Mission Control into fault meanwhile, README open points: then hold
    # and inspect are refused for that reason, which the page shows as well.)
    driver.find_element(By.ID, 'cmd-stop').click()
    wait(lambda: 'stop accepted' in text('reply'), 30, 'the stop reply')
    wait(lambda: text('state') in ('idle', 'fault'), 30, 'the state idle after stop')
    driver.find_element(By.ID, 'cmd-hold').click()
    wait(lambda: 'hold refused (refused): ' in text('reply'), 30, 'the refusal of hold while idle')
    print(f'refusal: {text("reply")!r} (state {text("state")})')
    assert ('no mission to hold' if text('state') == 'idle' else 'cannot hold while fault') in text('reply')
    speed = driver.find_element(By.ID, 'gait-speed')
    speed.clear()
    speed.send_keys('0.04')
    driver.find_element(By.ID, 'cmd-gait').click()
    wait(lambda: 'set_gait accepted' in text('reply'), 30, 'the set_gait reply')
    wait(lambda: text('speed') == '0.040', 30, 'the new speed in the status')
    driver.find_element(By.ID, 'cmd-inspect').click()
    wait(lambda: re.search(r'inspect (accepted|refused)', text('reply')), 30, 'the inspect reply')
    wait(lambda: driver.find_elements(By.CSS_SELECTOR, '#inspections tbody tr'), 60, 'a row in the inspection table')
    loop.run_until_complete(sleeper.close())
    loop.close()
