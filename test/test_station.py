"""fts-station, the web ground station: its page in a real browser against a live sim graph.

Headless Chromium (Debian's ``/usr/bin/chromium``, driven by Playwright, WebGL through
SwiftShader) loads the page from the station of a live ``ground_sortie`` graph started by
``fts-bringup --station`` with a token: the 3D view renders and changes as the vehicle moves;
the phase reads idle on the floor; a command with a wrong token is refused and nothing moves;
take-off moves the phase through take-off to the mission; a goal outside the fence is refused
with its reason; a goal moves the vehicle there and it holds it; land brings it down to
``landed``; when the plant stops, the page says it lost the vehicle within a second and greys
its flight buttons; when the graph is gone, that the connection is.
"""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import socket
import time
from pathlib import Path

import pytest

from fts_aerial.station.server import WEB_DIR, check_command, main

from live_helpers import Bringup, fresh_domain, wait_for

CHROMIUM = Path('/usr/bin/chromium')
#: Chromium as on a ground station without a GPU: WebGL drawn by SwiftShader, the page
#: composited in software (as Chromium does where it has no GPU; headless, it would composite
#: through SwiftShader as well, which took its GPU process from 4 % to 35 % of a core)
SOFTWARE_GPU = ['--enable-unsafe-swiftshader', '--use-gl=angle', '--use-angle=swiftshader',
                '--disable-gpu-compositing', '--num-raster-threads=1']


def test_a_command_needs_the_stations_token():
    assert check_command({}, None) is None
    assert check_command({'token': 's3'}, 's3') is None
    assert 'wrong token' in check_command({'token': 'x'}, 's3')
    assert 'wrong token' in check_command({}, 's3')
    assert 'wrong token' in check_command({'token': 3}, 's3')


def test_it_refuses_a_network_address_without_a_token(capsys):
    assert main(['--host', '0.0.0.0', '--port', '18080']) == 2
    assert 'without --token' in capsys.readouterr().err


def test_the_page_loads_nothing_from_outside_the_station():
    """Every script, style and import is a relative path of the package; the vendored
    library carries its licence."""
    page = (WEB_DIR / 'index.html').read_text()
    app = (WEB_DIR / 'app.js').read_text()
    for text in (page, app):
        assert not re.search(r'https?://', text), 'an absolute URL'
    imports = re.findall(r"from '([^']+)'", app) + re.findall(r'src="([^"]+)"', page) + \
        list(json.loads(re.search(r'type="importmap">(.*?)</script>', page).group(1))
             ['imports'].values())
    for target in imports:
        if target == 'three':
            continue  # the import map's name
        assert target.startswith('./'), target
        assert (WEB_DIR / target).is_file(), target
    assert 'MIT License' in (WEB_DIR / 'vendor' / 'THREE_LICENSE').read_text()


def _free_port_pair() -> int:
    """A port p with p and p + 1 free on 127.0.0.1."""
    for _ in range(50):
        with socket.socket() as a:
            a.bind(('127.0.0.1', 0))
            port = a.getsockname()[1]
        if port >= 65534:
            continue
        with socket.socket() as b:
            try:
                b.bind(('127.0.0.1', port + 1))
            except OSError:
                continue
        return port
    raise AssertionError('no two free ports next to each other')


def _wait(page, condition: str, timeout_ms: float = 30_000) -> None:
    """Wait until the JavaScript ``condition`` holds, polled every 100 ms (not at animation
    frames, which a software renderer on a busy machine draws few of)."""
    page.wait_for_function(condition, timeout=timeout_ms, polling=100)


def _press(page, selector: str) -> None:
    """Click a button through the DOM once it is enabled: headless Chromium's input pipeline
    stalls for seconds while the software renderer draws (the page's handlers run as for a
    real click; a disabled button takes no click, as for a user)."""
    _wait(page, f"!document.querySelector('{selector}').disabled")
    page.locator(selector).dispatch_event('click')


def _type(page, selector: str, text: str) -> None:
    """Set an input's text, as typing it would."""
    page.locator(selector).evaluate('(e, t) => { e.value = t; }', text)


def _canvas_png(page) -> bytes:
    """The 3D view's pixels as the page drew them (PNG)."""
    url = page.evaluate("document.querySelector('#view canvas').toDataURL('image/png')")
    return base64.b64decode(url.split(',', 1)[1])


@pytest.mark.live
@pytest.mark.browser
@pytest.mark.stall_tolerance(0.3, why="the page's lost-vehicle timeout (app.js STALE_S)")
def test_the_station_flies_a_sortie_from_a_real_browser(tmp_path):
    assert CHROMIUM.exists(), ('Chromium is not installed: apt-get install chromium (make test '
                               'installs it where it may)')
    from playwright.sync_api import sync_playwright
    port = _free_port_pair()
    run = Bringup(['--scenario', 'ground_sortie', '--duration', '0', '--station',
                   '--station-port', str(port), '--station-token', 's3cret'],
                  fresh_domain(), tmp_path / 'run')
    run.wait_up()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=SOFTWARE_GPU)
        try:
            # a small window: the software renderer draws each state on the CPU
            page = browser.new_page(viewport={'width': 800, 'height': 500})
            page.goto(f'http://127.0.0.1:{port}/')
            phase = page.locator('#phase')
            start = time.monotonic()

            def answer() -> str:
                return page.locator('#answer').inner_text()

            _wait(page, "document.querySelector('#phase').textContent === 'idle'", 60_000)
            first = _canvas_png(page)
            blank = page.evaluate("""() => { const c = document.createElement('canvas');
                const v = document.querySelector('#view canvas');
                c.width = v.width; c.height = v.height; return c.toDataURL('image/png'); }""")
            assert first != base64.b64decode(blank.split(',', 1)[1])  # drawn, not blank
            # a wrong token: refused, counted, and the vehicle stays on the floor
            _type(page, '#token', 'guess')
            _press(page, '#takeoff')
            _wait(page, "document.querySelector('#answer').className === 'refused'")
            assert 'wrong token' in answer()
            before = page.locator('#v_position').inner_text()
            # ten more states (1 s of them): long enough for a take-off to begin, were it
            # accepted
            seen = page.evaluate('window.fts.statesSeen')
            _wait(page, f'window.fts.statesSeen >= {seen + 10}')
            assert phase.inner_text() == 'idle'
            assert page.locator('#v_position').inner_text() == before  # nothing moved
            assert page.locator('#v_commands').inner_text() == '1'
            # take-off with the token: through take-off to the mission
            _type(page, '#token', 's3cret')
            _press(page, '#takeoff')
            _wait(page, "document.querySelector('#answer').className === 'ok'")
            _wait(page, "document.querySelector('#phase').textContent === 'mission'", 90_000)
            print(f'in the mission after {time.monotonic() - start:.1f} s')
            # a goal outside the fence: refused with the reason
            _type(page, '#gx', '50')
            _press(page, '#goal')
            _wait(page, "document.querySelector('#answer').textContent.includes('geofence')")
            assert 'refused' in page.locator('#answer').get_attribute('class')
            # a goal: the vehicle flies there (the page's own reading of it)
            _type(page, '#gx', '1.0')
            _type(page, '#gy', '0.5')
            _type(page, '#gz', '1.5')
            _press(page, '#goal')
            _wait(page, "document.querySelector('#answer').className === 'ok'")
            _wait(page, "parseFloat(document.querySelector('#v_error').textContent) < 0.1",
                  60_000)
            moved = _canvas_png(page)
            assert moved != first  # the view follows the vehicle
            # the recovery state: whole rotors, and the vehicle settles on its goal
            _wait(page, "document.querySelector('#v_recovery').textContent === "
                  "'rotors whole: holding the goal'")
            # land: down to landed, through every phase on the way, as the page showed them
            _press(page, '#land')
            _wait(page, "document.querySelector('#phase').textContent === 'landed'", 90_000)
            print(f'landed after {time.monotonic() - start:.1f} s')
            print('page timing', page.evaluate('window.fts.timing'))
            assert page.evaluate('window.fts.phasesSeen') == [
                'idle', 'takeoff', 'mission', 'landing', 'landed']
            # the vehicle's data stops (the plant first, as bringup stops the graph; bringup
            # then stops the rest, the station with it): the page says it lost the vehicle
            # (or the station) within a second, and sends nothing stale
            os.kill(run.pid_of('plant'), signal.SIGINT)
            _wait(page, "document.querySelector('#banner').textContent.includes('lost')",
                  5_000)
            # the page's own reading: the state's age when it first said so
            assert page.evaluate('window.fts.lostAtAgeS') < 1.0
            assert page.locator('#takeoff').is_disabled() and page.locator('#goal').is_disabled()
            # and when the whole graph (the station with it) is gone, that the link is (bringup
            # ends as after any node's death: it says which, exit 1)
            assert run.stop() in (0, 1), run.output()
            _wait(page, "document.querySelector('#banner').textContent.includes('connection')",
                  10_000)
        finally:
            browser.close()
            if run.proc.poll() is None:
                run.kill()
    wait_for(lambda: run.proc.poll() is not None, 30, 'bringup to end')


@pytest.mark.live
@pytest.mark.browser
def test_a_browser_without_webgl_keeps_the_panel_and_the_commands(tmp_path):
    """No WebGL (no GPU, no software fallback): the view says so, the rest of the page works:
    it connects, says it has no vehicle state yet, keeps the flight buttons grey and ABORT at
    hand, and a command gets the station's answer (here: no controller to carry it out)."""
    assert CHROMIUM.exists(), 'Chromium is not installed: apt-get install chromium'
    import subprocess
    import sys

    from playwright.sync_api import sync_playwright

    from live_helpers import ROOT, live_env
    port = _free_port_pair()
    out = open(tmp_path / 'station.out', 'wb')
    station = subprocess.Popen([sys.executable, '-m', 'fts_aerial.station.server', '--port',
                                str(port)], cwd=ROOT, env=live_env(fresh_domain()),
                               stdout=out, stderr=subprocess.STDOUT)
    try:
        wait_for(lambda: b'fts-station: http' in (tmp_path / 'station.out').read_bytes(), 60,
                 'the station to serve its page')
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM),
                                         args=['--disable-webgl', '--disable-gpu'])
            try:
                page = browser.new_page(viewport={'width': 800, 'height': 500})
                page.goto(f'http://127.0.0.1:{port}/')
                _wait(page, "document.querySelector('#banner').textContent === "
                      "'no vehicle state yet'")
                assert page.evaluate('window.fts.webgl') is False
                assert 'no WebGL' in page.locator('#no3d').inner_text()
                assert page.locator('#takeoff').is_disabled()
                _press(page, '#abort')
                _wait(page, "document.querySelector('#answer').className === 'refused'")
                assert 'is not available' in page.locator('#answer').inner_text()
            finally:
                browser.close()
    finally:
        station.send_signal(signal.SIGINT)
        assert station.wait(30) == 0, (tmp_path / 'station.out').read_text()
        out.close()


@pytest.mark.live
def test_the_preflight_table_reaches_the_station_latched(monkeypatch):
    """A check's rows published before the station subscribed (latched) show in its state."""
    import rclpy

    from fts_aerial.core.preflight import Row, Verdict
    from fts_aerial.preflight import publish_report
    from fts_aerial.station.server import StationNode
    monkeypatch.setenv('ROS_DOMAIN_ID', str(fresh_domain()))
    rclpy.init()
    try:
        checker = rclpy.create_node('preflight_test', namespace='/fts')
        rows = [Row('mocap rate', Verdict.GO, '100.0 Hz'),
                Row('MAVLink link', Verdict.NO_GO, 'no heartbeat', 'check the URL')]
        pub = publish_report(checker, rows, profile='sitl', duration_s=3.0)
        station = StationNode(((-5.0, -5.0, 0.0), (5.0, 5.0, 4.0)), None)

        def arrived() -> bool:
            rclpy.spin_once(station.node, timeout_sec=0.05)
            rclpy.spin_once(checker, timeout_sec=0.0)
            return station.snapshot()['preflight'] is not None
        wait_for(arrived, 30, 'the latched report')
        report = station.snapshot()['preflight']
        assert report['verdict'] == 'no-go'
        assert [(r['check'], r['verdict'], r['fix']) for r in report['rows']] == [
            ('mocap rate', 'go', ''), ('MAVLink link', 'no-go', 'check the URL')]
        checker.destroy_publisher(pub)
        station.node.destroy_node()
        checker.destroy_node()
    finally:
        rclpy.try_shutdown()
