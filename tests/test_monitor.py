"""The live monitor over loopback UDP: equivalence with replay, impaired links, signing, link loss,
a killed monitor's recording, the --json summary, the web page and the Foxglove server."""

from __future__ import annotations

import json
import re
import os
import shutil
import signal
import subprocess
import sys
import threading
import warnings

import numpy as np
import pytest

import streamest
from streamest.config.builtin import builtin_path
from streamest.ekf import state as ekf
from streamest.ekf.replay import replay
from streamest.ekf.step import finish, run_span
from streamest.spec.model_file import load_model
from streamest.ekf.output import flat_final, summary
from streamest.live.loopback import free_udp_port, loopback
from streamest.live.views import render
from streamest.telemetry.frames import Telemetry
from streamest.telemetry.mcap_io import Recording, RecoveryWarning

SPEED = 100.0  # x real time: 3,000 frames/s


free_port = free_udp_port


@pytest.fixture(scope="module")
def steady_long(tmp_path_factory):
    """12 minutes of the steady scenario (seed 11): the accelerometers are in the filter after the 500 s switch-on."""
    path = tmp_path_factory.mktemp("live") / "steady.mcap"
    streamest.simulate("steady", path, hours=0.2, seed=11)
    return path


def run_live(recording, play_kw: dict | None = None, mon_kw: dict | None = None, plays: list | None = None):
    """Play over loopback UDP into a monitor: (summary, what each play sent)."""
    return loopback(recording, plays or [play_kw or {}], mon_kw, speed=SPEED)


def _flat(final: dict) -> tuple[np.ndarray, np.ndarray]:
    return np.array(flat_final(final), float), np.array(flat_final(final, "sigma"), float)


@pytest.mark.boundscheck
def test_loss_free_link_equals_replay(steady_long, tmp_path):
    """Over a loss-free link the monitor's estimates equal replay's within 1e-9, and its recording replays to them."""
    ref = streamest.replay(steady_long, tmp_path / "ref.mcap")
    live = tmp_path / "live.mcap"
    res, (sent,) = run_live(steady_long, mon_kw={"output": live})
    assert sent["lost"] == 0 and res["link"]["lost"] == 0 and res["link"]["bad_crc"] == 0
    assert res["frames"] == ref["frames"] == sent["frames"]
    v_ref, s_ref = _flat(ref["final"])
    v, s = _flat(res["final"])
    assert np.max(np.abs(v - v_ref)) <= 1e-9 and np.max(np.abs(s - s_ref)) <= 1e-9
    assert res["nis"] == pytest.approx(ref["nis"], abs=1e-9) and res["accepted"] == ref["accepted"]
    assert ref["accepted"]["Y1"] > 0  # the accelerometers took part
    # the estimate stream as published equals replay's estimate recording, sample by sample
    a = Recording(tmp_path / "ref.mcap").read_series(["/estimate/rate_rad_s", "/estimate/accel_bias_m_s2"])[0]
    b = Recording(live).read_series(["/estimate/rate_rad_s", "/estimate/accel_bias_m_s2"])[0]
    for topic in a:
        assert np.array_equal(a[topic].t_ns, b[topic].t_ns)
        assert np.max(np.abs(a[topic].value - b[topic].value)) <= 1e-9
    # the live recording holds the telemetry: replaying it gives the same result again
    again = streamest.replay(live)
    assert np.max(np.abs(_flat(again["final"])[0] - v_ref)) <= 1e-9


def test_impaired_link_counts_and_stays_within_two_sigma(steady_long):
    """5 % loss, duplicates, reordering, delay, corrupted and truncated packets: no crash, counts add up,
    the final estimates are within 2 sigma of the loss-free replay."""
    ref = streamest.replay(steady_long)
    imp = "loss=0.05,dup=0.02,reorder=0.02,delay=0.2,corrupt=0.02,truncate=0.01"
    snaps: list = []
    res, (sent,) = run_live(steady_long, {"impair": imp, "seed": 4}, {"view": snaps.append})
    lk = res["link"]
    assert sent["lost"] > 0 and sent["duplicated"] > 0 and sent["corrupted"] > 0 and sent["truncated"] > 0
    # the CRC covers every byte flipped (a duplicated bad packet counts twice)
    assert sent["corrupted"] <= lk["bad_crc"] <= sent["corrupted"] + sent["duplicated"]
    assert sent["truncated"] <= lk["truncated"] <= sent["truncated"] + sent["duplicated"]
    # every second copy is dropped as a duplicate, unless it was a bad packet (counted above) or came late
    bad_copies = (lk["bad_crc"] - sent["corrupted"]) + (lk["truncated"] - sent["truncated"])
    assert sent["duplicated"] - bad_copies - lk["late"] <= lk["duplicates"] <= sent["duplicated"]
    assert lk["reordered"] > 0
    # every frame sent is either passed on or counted lost (bar the very last ones)
    missing = sent["frames"] - (lk["frames"] + lk["lost"])
    assert 0 <= missing <= 5, (sent, lk)
    assert lk["lost"] >= sent["lost_frames"]
    v_ref, s_ref = _flat(ref["final"])
    v, _ = _flat(res["final"])
    z = np.abs(v - v_ref) / s_ref
    assert np.max(z) < 2.0, np.max(z)
    assert any(a["name"] == "loss" for a in res["alarms"])
    # the terminal view of the last snapshot: estimates with sigma, innovations, link counters, alarms
    page = render(snaps[-1])
    assert "rate_rad_s:" in page and "+-" in page and f"lost {lk['lost']}" in page and "NIS" in page
    assert "ALARM loss" in page or "no alarms" in page


def test_every_frame_the_sender_sent_is_passed_on_or_counted_lost(steady_long, tmp_path):
    """A receive buffer far too small for 1000x real time drops bursts of datagrams in the kernel, long
    gaps among them (the frame counter alone calls those telemetry gaps): the sender's own count of
    frames sent (MSS_SOURCE) makes each one count as lost."""
    cfg = tmp_path / "monitor.toml"
    cfg.write_text(builtin_path("monitor.toml").read_text().replace("receive_buffer_MB = 32.0", "receive_buffer_MB = 0.02"))
    dropped = 0
    for _ in range(3):  # a machine busy enough to slow the player may let a pass through whole: again
        res, (sent,) = loopback(steady_long, [{}], {"config": cfg}, speed=1000.0)
        lk = res["link"]
        assert 0 < lk["receive_buffer_bytes"] < 1 << 20
        # every frame up to the sender's last count that arrived (play ends with it, thrice) is passed
        # on or counted lost; only frames sent after the last count that arrived can be unaccounted
        assert lk["sender_frames"] <= sent["frames"]
        assert lk["sender_frames"] <= lk["frames"] + lk["lost"] <= sent["frames"], (sent["frames"], lk)
        dropped = sent["frames"] - lk["frames"]
        if dropped:
            break
    assert dropped > 0 and lk["lost"] >= dropped - (sent["frames"] - lk["sender_frames"]), lk


def test_signed_link_rejects_unsigned_and_forged(steady_long, tmp_path):
    key = tmp_path / "key.txt"
    key.write_text("ground station passphrase\n")
    res, (sent,) = run_live(steady_long, {"signing_key": key, "impair": "unsigned=0.05,forged=0.05", "seed": 2,
                                          "end_s": 120.0}, {"signing_key": key})
    lk = res["link"]
    assert sent["unsigned"] > 0 and sent["forged"] > 0
    assert lk["bad_signature"] == sent["unsigned"] + sent["forged"]
    assert lk["frames"] + lk["lost"] == sent["frames"]
    # without the key on the sender every packet is refused
    res2, (sent2,) = run_live(steady_long, {"end_s": 10.0}, {"signing_key": key})
    assert res2["frames"] == 0 and res2["link"]["bad_signature"] >= sent2["frames"]


@pytest.mark.boundscheck
def test_link_loss_and_gap_then_resume(pass_recording, tmp_path):
    """A firing, a 2150 s jump, the pass's 8 s telemetry gap and a silent link in between: the monitor
    carries on without a restart, flags them, and equals the EKF run over the same two windows."""
    cfg = tmp_path / "monitor.toml"
    cfg.write_text(builtin_path("monitor.toml").read_text().replace("link_loss_s = 2.0", "link_loss_s = 0.3"))
    windows = [(2650.0, 2800.0), (4950.0, 5050.0)]
    plays = [{"start_s": windows[0][0], "end_s": windows[0][1]},
             {"start_s": windows[1][0], "end_s": windows[1][1], "silence_before_s": 1.0}]
    res, sent = run_live(pass_recording, plays=plays, mon_kw={"config": cfg, "exit_after_idle_s": 1.5})
    lk = res["link"]
    # silent between the halves, and again at the end before --exit-after-idle
    assert lk["link_losses"] == 2 and lk["gaps"] == 2 and lk["lost"] == 0
    names = [(a["what"], a["name"]) for a in res["alarms"]]
    assert ("raised", "link_lost") in names and ("cleared", "link_lost") in names and ("raised", "gap") in names
    # the reference: the EKF over the two windows' telemetry (its result does not depend on the cut)
    rec = Recording(pass_recording)
    body = rec.body()
    tel = Telemetry.concat([rec.read(a, b) for a, b in windows], body.accel_names)
    model = load_model(body)
    g = tel.frames.gyro_rad_s[:30].astype(float).mean(axis=0) @ np.linalg.pinv(body.gyro.axes).T
    run = ekf.EkfRun(model, body, *ekf.initial_state(model, body, g))
    run_span(run, tel)
    finish(run)
    ref = summary(run)
    assert res["passes"] == ref["passes"] == 2
    assert res["frames"] == ref["frames"] == sum(p["frames"] for p in sent)
    assert np.max(np.abs(_flat(res["final"])[0] - _flat(ref["final"])[0])) <= 1e-9


def test_tcp_link_accepts_the_next_connection(steady_long):
    """Over TCP each play is a connection; when one closes the monitor takes the next, and the two
    halves together equal replay over the whole window."""
    res, sent = loopback(steady_long, [{"end_s": 30.0}, {"start_s": 30.0, "end_s": 60.0}], transport="tcp")
    assert res["link"]["reconnects"] == 2 and res["link"]["lost"] == 0 and res["passes"] == 1
    ref = summary(replay(steady_long, window_s=(0.0, 60.0)))
    assert res["frames"] == ref["frames"] == sum(p["frames"] for p in sent) == 1800
    assert np.max(np.abs(_flat(res["final"])[0] - _flat(ref["final"])[0])) <= 1e-9


def test_other_body_raises_the_body_alarm(steady_long, tmp_path):
    """The sender announces its body; a monitor configured with another one says so."""
    other = tmp_path / "other.toml"
    other.write_text(builtin_path("sloshsat.toml").read_text().replace("mass_kg = 129.0", "mass_kg = 130.0", 1))
    assert other.read_text() != builtin_path("sloshsat.toml").read_text()
    res, _ = run_live(steady_long, {"end_s": 5.0}, {"body": other})
    assert ("raised", "body") in [(a["what"], a["name"]) for a in res["alarms"]]
    same, _ = run_live(steady_long, {"end_s": 5.0})
    assert "body" not in [a["name"] for a in same["alarms"]]


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "streamest.cli", *args]


def test_cli_json_summary_has_replays_keys_and_link_stats(steady_long, tmp_path):
    port = free_port()
    mon = subprocess.Popen(_cli("monitor", "--link", f"udpin:127.0.0.1:{port}", "--exit-after-idle", "5", "--json"),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "listening on" in mon.stderr.readline()
        play = subprocess.run(_cli("play", str(steady_long), "--link", f"udpout:127.0.0.1:{port}", "--speed", "100",
                                   "--end", "60", "--json"), capture_output=True, text=True, timeout=120)
        assert play.returncode == 0, play.stderr
        out, err = mon.communicate(timeout=120)
    finally:
        mon.kill()
    assert mon.returncode == 0, err
    res = json.loads(out)
    ref = streamest.replay(steady_long)
    assert set(ref) - {"truth_check"} <= set(res)
    for k in ("received", "bad_crc", "duplicates", "reordered", "lost", "bad_signature"):
        assert k in res["link"]
    assert res["link"]["frames"] == json.loads(play.stdout)["frames"] == 1800


def test_ctrl_c_ends_the_pass_with_its_summary_and_a_complete_recording(steady_long, tmp_path):
    port = free_port()
    live = tmp_path / "live.mcap"
    # A shell's background job (nohup ... &) starts with SIGINT ignored, and a child inherits that:
    # Ctrl-C must reach the monitor as it would at a terminal.
    mon = subprocess.Popen(_cli("monitor", "--link", f"udpin:127.0.0.1:{port}", "-o", str(live), "--json"),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert "listening on" in mon.stderr.readline()
        subprocess.run(_cli("play", str(steady_long), "--link", f"udpout:127.0.0.1:{port}", "--speed", "100",
                            "--end", "30", "--quiet"), check=True, timeout=120)
        mon.send_signal(signal.SIGINT)
        try:
            out, err = mon.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the monitor did not end within 180 s of Ctrl-C; load average {os.getloadavg()}")
    finally:
        mon.kill()
    assert mon.returncode == 130, err  # interrupted (docs/cli.md), after finishing the pass and its recording
    res = json.loads(out)
    assert res["interrupted"] is True
    rec = Recording(live)
    n = len(rec.read().frames)
    assert rec.complete and 0 < res["frames"] == n <= 900, (res["frames"], n, res.get("link"))


def test_killed_monitor_loses_at_most_about_a_second(steady_long, tmp_path):
    """SIGKILL mid-pass: the recording is readable (recovered) and holds all but the last ~1 s of wall time."""
    port = free_port()
    live = tmp_path / "live.mcap"
    speed = 10.0
    mon = subprocess.Popen(_cli("monitor", "--link", f"udpin:127.0.0.1:{port}", "-o", str(live)),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    play = None
    try:
        assert "listening on" in mon.stderr.readline()
        play = subprocess.Popen(_cli("play", str(steady_long), "--link", f"udpout:127.0.0.1:{port}", "--speed",
                                     str(speed), "--quiet"), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        passed = 0
        for line in mon.stdout:  # one status line per view interval (0.5 s) off a terminal
            passed = int(line.split(" passed ")[1].split()[0])
            if passed > 3000:
                break
        mon.send_signal(signal.SIGKILL)
        mon.wait(timeout=30)
    finally:
        mon.kill()
        if play is not None:
            play.kill()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecoveryWarning)
        rec = Recording(live)
        tel = rec.read()
    assert any(issubclass(w.category, RecoveryWarning) for w in caught) or not rec.complete
    budget = int(1.0 * speed * 30) + 30  # 1 s of wall time at 10x, and the reorder window
    assert len(tel.frames) >= passed - budget, (len(tel.frames), passed)
    assert np.all(np.diff(tel.frames.counter.astype(np.int64)) == 1)  # nothing good lost in between


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed (.ci/run installs it)")
def test_web_page_plots_update_in_headless_chromium(steady_long):
    pw = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    seen: dict = {}
    stop = threading.Event()

    def browse(url: str):
        try:
            with pw.sync_playwright() as p:
                b = p.chromium.launch(executable_path=shutil.which("chromium"),
                                      args=["--no-sandbox", "--disable-gpu", "--disable-background-networking"])
                page = b.new_page()
                page.goto(url)
                page.wait_for_function("Number(document.body.dataset.samples || 0) > 0", timeout=30_000)
                seen["first"] = int(page.eval_on_selector("#plot-rate_rad_s", "c => c.dataset.points"))
                s1 = int(page.evaluate("document.body.dataset.samples"))
                page.wait_for_function(f"Number(document.body.dataset.samples) > {s1 + 5}", timeout=30_000)
                seen["later"] = int(page.eval_on_selector("#plot-rate_rad_s", "c => c.dataset.points"))
                seen["status"] = page.inner_text("#status")
                seen["yticks"] = json.loads(page.eval_on_selector("#plot-rate_rad_s", "c => c.dataset.yticks"))
                seen["xticks"] = json.loads(page.eval_on_selector("#plot-rate_rad_s", "c => c.dataset.xticks"))
                seen["title"] = page.inner_text("#plots .plot h2")
                b.close()
        except Exception as exc:  # noqa: BLE001 - reported by the assertions below
            seen["error"] = repr(exc)
        finally:
            stop.set()

    loopback(steady_long, [{"stop": stop.is_set}], {"web_port": 0, "stop": stop.is_set, "exit_after_idle_s": None,
                                                   "ready": lambda served: threading.Thread(
                                                       target=browse, args=(served["web"],), daemon=True).start()},
             speed=10.0)
    assert "error" not in seen, seen.get("error")
    assert seen["later"] > seen["first"] > 0
    assert "received" in seen["status"]
    # Read at a glance: round ticks with their unit and prefix, a time axis in s/min/h, the unit in the title
    assert len(seen["yticks"]) >= 2 and all(re.fullmatch(r"-?\d+(\.\d{1,6})? [nµm]?rad/s", t) for t in seen["yticks"]), seen
    assert len(seen["xticks"]) >= 2 and all(re.fullmatch(r"\d+(\.\d+)? (s|min|h)", t) for t in seen["xticks"]), seen
    assert seen["title"].endswith(", rad/s")


def test_foxglove_websocket_client_receives_estimates(steady_long):
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed")
    websockets = pytest.importorskip("websockets.sync.client", reason="websockets is not installed")
    from streamest.telemetry.schema import message_class

    got: dict = {}
    stop = threading.Event()

    def client(url: str):
        try:
            with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=30) as ws:
                chans = {}
                while "/estimate/rate_rad_s" not in chans:
                    m = ws.recv(timeout=60)
                    if isinstance(m, str):
                        d = json.loads(m)
                        if d.get("op") == "advertise":
                            chans.update({c["topic"]: c for c in d["channels"]})
                ch = chans["/estimate/rate_rad_s"]
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": ch["id"]}]}))
                while "names" not in got:
                    m = ws.recv(timeout=60)
                    if isinstance(m, bytes) and m[0] == 1:  # messageData: opcode, subscription id, log time, payload
                        msg = message_class("Estimate").FromString(m[1 + 4 + 8:])
                        got["names"] = list(msg.names)
                        got["value"] = list(msg.value)
                        got["schema"] = ch["schemaName"]
        except Exception as exc:  # noqa: BLE001
            got["error"] = repr(exc)
        finally:
            stop.set()

    loopback(steady_long, [{"stop": stop.is_set}], {"foxglove_port": 0, "stop": stop.is_set, "exit_after_idle_s": None,
                                                   "ready": lambda served: threading.Thread(
                                                       target=client, args=(served["foxglove"],), daemon=True).start()},
             speed=10.0)  # 72 s of estimates to subscribe to, even on a loaded machine
    assert "error" not in got, got.get("error")
    assert got["schema"] == "streamest.v1.Estimate"
    assert got["names"] == ["rate_rad_s[x]", "rate_rad_s[y]", "rate_rad_s[z]"] and abs(got["value"][1]) > 0.1



@pytest.mark.parametrize("subprotocol", ["foxglove.sdk.v1", "foxglove.websocket.v1"])
def test_foxglove_advertises_every_topic_to_a_client_that_connects_first(subprotocol):
    """The channels exist before the server accepts a client, so the first advertisement a client gets
    already names every estimate block (a channel created while a client connects could be advertised
    and then refused when subscribed to, as happened under CPU load). Both names of the protocol are
    served (older Foxglove apps and Lichtblick ask for foxglove.websocket.v1), and the events too."""
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed")
    websockets = pytest.importorskip("websockets.sync.client", reason="websockets is not installed")
    from streamest.config.body import load_body
    from streamest.ekf.output import estimate_topics
    from streamest.live.foxglove_sink import FoxgloveSink
    from streamest.telemetry.frames import Event, Series, Telemetry
    from streamest.telemetry.schema import message_class

    topics = {"/mss/events": "Event"} | estimate_topics(load_model(load_body(None)))
    sink = FoxgloveSink(0, topics=topics)
    try:
        with websockets.connect(sink.url, subprotocols=[subprotocol], open_timeout=30) as ws:
            assert ws.subprotocol == subprotocol
            chans: dict = {}
            while not set(topics) <= set(chans):
                d = json.loads(ws.recv(timeout=30))
                if d.get("op") == "advertise":
                    chans |= {c["topic"]: c for c in d["channels"]}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": chans["/mss/events"]["id"]}]}))
            tel = Telemetry(Series.empty("MssFrames", ("Y1",)), Series.empty("Housekeeping", ("Y1",)),
                            [Event(5_000_000_000, "firing", "T1", 0.5, 1.0, "a firing")])
            got = None
            for _ in range(100):  # the subscription takes effect on the server's own time
                sink.telemetry(None, tel)
                try:
                    m = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(m, bytes) and m[0] == 1:
                    got = message_class("Event").FromString(m[1 + 4 + 8:])
                    break
    finally:
        sink.close(None)
    assert {"/estimate/rate_rad_s", "/estimate/innovations", "/link/status", "/mss/events"} <= set(chans)
    assert got is not None and got.name == "T1" and got.kind == "firing" and chans["/mss/events"]["schemaName"] == \
        "streamest.v1.Event"


class _SlowEstimator:
    """A sink that keeps the monitor's thread busy with Python work (so the GIL still switches), a fixed
    amount per frame: about 1-2 ms on this machine, several times slower than 100x real time delivers them."""

    def started(self, mon): pass

    def telemetry(self, mon, tel):
        for _ in range(len(tel.frames)):
            sum(range(40_000))

    def estimates(self, mon, series): pass

    def tick(self, mon): pass

    def close(self, mon): pass


def _busy(n: int) -> list:
    """n processes that keep a core busy each (the machine under load)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def test_a_busy_estimator_falls_behind_and_catches_up_without_loss(steady_long):
    """The monitor's thread is several times too slow for 100x real time: the receive thread queues the
    datagrams instead of the socket buffer overflowing, the monitor shows how far behind it is, and
    every frame sent is passed on."""
    snaps: list = []
    res, (sent,) = run_live(steady_long, {"end_s": 300.0}, {"exit_after_idle_s": 3.0, "view": snaps.append,
                                              "sinks": [_SlowEstimator()]})
    lk = res["link"]
    assert lk["lost"] == 0 and lk["overflow"] == 0 and lk["frames"] == sent["frames"], (lk, sent["frames"])
    queued = max(s["behind"]["datagrams"] for s in snaps)
    assert queued > 0, "the view never showed a backlog: the test does not load the estimator"


def test_loss_free_link_loses_nothing_with_the_cpu_busy(steady_long):
    """Three busy loops beside the player and the monitor on 2 cores: every frame sent is passed on."""
    busy = _busy(3)
    try:
        res, (sent,) = run_live(steady_long, {}, {"exit_after_idle_s": 3.0})
    finally:
        for p in busy:
            p.kill()
            p.wait()
    lk = res["link"]
    assert sent["lost"] == 0 and lk["overflow"] == 0
    assert lk["lost"] == 0 and lk["frames"] == sent["frames"], (lk["frames"], sent["frames"])
