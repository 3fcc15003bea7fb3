"""Graph runtime: config validation, queues, supervision, Zenoh across processes
and hosts, safe stop, clean shutdown."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from core.config_loader import ConfigError
from deploy.graph import graph_from_dict
from deploy.inbox import Inbox
from deploy.launcher import ProcessLauncher, ThreadLauncher, start_order
from tests.helpers import chain, values, wait_for

REPO = Path(__file__).resolve().parents[1]


def test_config_errors_name_the_field(tmp_path):
    good = chain(tmp_path / "s.txt")
    cases = [
        (lambda g: g["nodes"]["src"].update({"class": "tests.graph_nodes.Nope"}), "nodes.src.class"),
        (lambda g: g["nodes"]["src"]["publishes"].update({"bogus": "/x"}), "nodes.src.publishes.bogus"),
        (lambda g: g["nodes"]["dbl"]["publishes"].update({"out": "/a"}), "topic /a already published by"),
        (lambda g: g["nodes"]["sink"]["subscribes"]["in"].update({"topic": "/nowhere"}), "no node publishes /nowhere"),
        (lambda g: g["nodes"]["src"]["params"].update({"count": "many"}), "nodes.src.params.count"),
        (lambda g: g["nodes"]["sink"]["subscribes"]["in"].update({"queue": "lifo"}), "nodes.sink.subscribes.in.queue"),
        (lambda g: g["nodes"]["src"].update({"host": "elsewhere"}), "unknown host"),
        (lambda g: g["nodes"]["sink"]["subscribes"].update({"in": "/_graph/heartbeat"}), "carries Heartbeat"),
        (lambda g: g["nodes"]["src"].update({"realtime_priority": 99}), "nodes.src.realtime_priority"),
        (lambda g: g["nodes"]["src"].update({"cpus": [-1]}), "nodes.src.cpus"),
        (lambda g: g.update({"clock": {"mode": "lockstep", "step_hz": 50}}), "nodes.src.rate_hz"),
        (lambda g: g.update({"clock": {"mode": "lockstep", "step_hz": 0}}), "clock.step_hz"),
        (lambda g: g.update({"clock": {"mode": "lockstep"}, "hosts": {"a": {}, "b": {}}})
         or [n.update({"host": h}) for n, h in zip(g["nodes"].values(), "aab")], "lockstep runs on one host"),
        (lambda g: g.update({"clock": {"mode": "sometimes"}}), "clock.mode"),
    ]
    for mutate, expected in cases:
        data = yaml.safe_load(yaml.safe_dump(good))
        mutate(data)
        with pytest.raises(ConfigError, match=expected.replace(".", r"\.")):
            graph_from_dict(data, "g.yaml")


def test_start_order_puts_publishers_first(tmp_path):
    data = chain(tmp_path / "s.txt")
    data["nodes"] = dict(reversed(list(data["nodes"].items())))  # declared sink first
    graph = graph_from_dict(data)
    assert start_order(graph, graph.processes()) == ["src", "dbl", "sink"]


def test_inbox_policies_and_drop_counts():
    inbox = Inbox({"cam": ("latest", 1), "cmd": ("fifo", 3)})
    for i in range(5):
        inbox.put("cam", i)
    for i in range(5):
        inbox.put("cmd", i)
    got = []
    while (item := inbox.get(0.0)) is not None:
        got.append(item)
    # latest-only keeps the newest frame; the FIFO keeps the 3 newest commands, in order
    assert got == [("cam", 4), ("cmd", 2), ("cmd", 3), ("cmd", 4)]
    assert inbox.drops == {"cam": 4, "cmd": 2}
    assert inbox.get(0.01) is None


def test_thread_launcher_delivers_in_order(tmp_path):
    sink = tmp_path / "sink.txt"
    launcher = ThreadLauncher(graph_from_dict(chain(sink)))
    threading.Timer(5.0, launcher.request_stop).start()
    stopper = threading.Thread(target=lambda: wait_for(lambda: len(values(sink)) == 50, 5.0) and launcher.request_stop())
    stopper.start()
    result = launcher.run()
    stopper.join()
    assert result.ok
    assert values(sink) == [f"{2 * i}" for i in range(1, 51)]


def test_processes_over_zenoh_deliver_in_order(tmp_path):
    sink = tmp_path / "sink.txt"
    launcher = ProcessLauncher(graph_from_dict(chain(sink)))
    stopper = threading.Thread(target=lambda: wait_for(lambda: len(values(sink)) == 50, 60.0) and launcher.request_stop())
    stopper.start()
    result = launcher.run(duration_s=60.0)
    stopper.join()
    assert result.ok
    assert values(sink) == [f"{2 * i}" for i in range(1, 51)]
    assert all(w.popen.returncode is not None for w in launcher.workers)  # every process reaped


@pytest.mark.parametrize("launcher", [ThreadLauncher, ProcessLauncher])
def test_lockstep_delivers_every_message_at_its_step_whatever_the_load(tmp_path, launcher):
    """A sink 20x slower than the source's rate on a latest-only queue: on the wall clock it skips most
    messages; in lockstep simulated time waits for it, so it gets all 50, each one step per hop after it
    was sent (source tick at step k-1 -> doubler at k -> sink at k+1), and the run's duration is simulated."""
    sink = tmp_path / "sink.txt"
    data = chain(sink)
    data["clock"] = {"mode": "lockstep", "step_hz": 100}
    for name in ("dbl", "sink"):
        data["nodes"][name]["subscribes"]["in"]["queue"] = "latest"
    data["nodes"]["sink"]["params"].update(delay_s=0.02, with_time=True)
    start = time.monotonic()
    result = launcher(graph_from_dict(data)).run(duration_s=0.6)
    assert result.ok
    assert time.monotonic() - start > 50 * 0.02  # simulated time waited for the slow sink
    lines = [line.split() for line in values(sink)]
    assert [(v, int(t)) for v, t in lines] == [(f"{2 * i}", (i + 1) * 10_000_000) for i in range(1, 51)]


def test_lockstep_clock_counts_only_what_a_step_published():
    """The supervisor's side of the protocol: who acts in a step, and how many messages each port waits for."""
    from deploy.lockstep import LockstepMaster
    from deploy.transport import LocalBus

    graph = graph_from_dict({**chain(Path("unused")), "clock": {"mode": "lockstep", "step_hz": 100}})
    master = LockstepMaster(graph, LocalBus())
    first = master.next_tick()
    assert first.acting == ("src", "dbl", "sink") and first.ticking == ("src",)  # every node answers step 0
    master.published, master.delivered = {"/a": 1}, {"dbl:in": 0, "sink:in": 0}
    master.step = 1
    second = master.next_tick()
    assert second.acting == ("src", "dbl") and second.expected == {"dbl:in": 1}  # the sink has nothing new
    graph = graph_from_dict({**chain(Path("unused"), rate=30.0), "clock": {"mode": "lockstep", "step_hz": 100}})
    master = LockstepMaster(graph, LocalBus())
    ticks = []
    for step in range(10):
        master.step = step
        ticks.append("src" in master.next_tick().ticking)
    assert ticks == [True, False, False, True, False, False, True, False, False, True]  # 30 Hz: every 3rd step


def test_two_hosts_with_explicit_endpoints(tmp_path):
    from deploy.transport import free_loopback_endpoint

    sink = tmp_path / "sink.txt"
    a, b = free_loopback_endpoint(), free_loopback_endpoint()
    data = chain(sink)
    data["hosts"] = {"arm_pc": {"listen": [a]}, "gpu_pc": {"listen": [b], "connect": [a]}}
    for name in ("src", "sink"):
        data["nodes"][name]["host"] = "arm_pc"
    data["nodes"]["dbl"]["host"] = "gpu_pc"  # the middle of the chain on the other host: two hops across
    graph = graph_from_dict(data)
    arm, gpu = ProcessLauncher(graph, "arm_pc"), ProcessLauncher(graph, "gpu_pc")
    results = {}
    threads = [threading.Thread(target=lambda n=n, l=l: results.update({n: l.run(duration_s=60.0)}))
               for n, l in (("arm", arm), ("gpu", gpu))]
    for t in threads:
        t.start()
    done = wait_for(lambda: len(values(sink)) == 50, 60.0)
    arm.request_stop()
    gpu.request_stop()
    for t in threads:
        t.join(30)
    assert done, values(sink)
    assert values(sink) == [f"{2 * i}" for i in range(1, 51)]


def test_hosts_with_the_labs_certificates_talk_over_mutual_tls_and_a_stranger_hears_nothing(tmp_path):
    """Two routers on loopback TLS, each with a certificate of the lab's CA: a message crosses. A router whose
    certificate another CA signed is refused, and a key others can read is refused before anything opens."""
    from deploy.graph import TLSSpec
    from deploy.transport import BusError, ZenohBus, free_loopback_endpoint

    from tests.helpers import lab_certificates

    lab = lab_certificates(tmp_path / "lab", ("arm_pc", "gpu_pc"))
    stranger = lab_certificates(tmp_path / "other", ("laptop",), ca_name="someone else's ca")["laptop"]
    endpoint = "tls/" + free_loopback_endpoint().split("/", 1)[1]
    arm = ZenohBus("g", "router", [endpoint], [], TLSSpec(**lab["arm_pc"]))
    heard: list[bytes] = []
    arm.subscribe("/joints", lambda env: heard.append(env.payload))
    try:
        for tls, expect in ((TLSSpec(**lab["gpu_pc"]), True), (TLSSpec(**{**stranger, "root_ca": lab["gpu_pc"]["root_ca"]}), False)):
            heard.clear()
            other = ZenohBus("g", "router", [], [endpoint], tls)
            publisher = other.publisher("/joints")
            wait_for(publisher.matched, 5.0)
            for _ in range(10):
                publisher.put(b"q")
                time.sleep(0.05)
            assert wait_for(lambda: len(heard) >= 5, 3.0) == expect, (tls, heard)
            other.close()
    finally:
        arm.close()
    readable = tmp_path / "lab" / "arm_pc.key"
    readable.chmod(0o644)
    with pytest.raises(BusError, match="chmod 600"):
        ZenohBus("g", "router", [endpoint], [], TLSSpec(**lab["arm_pc"]))


def test_a_lab_host_may_publish_only_its_own_nodes_topics(tmp_path):
    """Per-host publish permissions: a host's router drops what a peer (named by its certificate) puts on a
    topic that node of another host publishes; the peer's own topics, the system topics and this host's own
    clients pass."""
    from deploy.graph import TLSSpec
    from deploy.transport import ZenohBus, free_loopback_endpoint

    from tests.helpers import lab_certificates

    lab = lab_certificates(tmp_path / "lab", ("arm_pc", "gpu_pc"))
    data = chain(tmp_path / "unused")
    data["hosts"] = {"arm_pc": {"listen": ["tls/127.0.0.1:1"], "tls": lab["arm_pc"]},
                     "gpu_pc": {"connect": ["tls/127.0.0.1:1"], "tls": lab["gpu_pc"]}}
    for name in ("src", "sink"):
        data["nodes"][name]["host"] = "arm_pc"
    data["nodes"]["dbl"]["host"] = "gpu_pc"
    graph = graph_from_dict(data)
    assert graph.peer_publish_denials("arm_pc") == {"gpu_pc": ["/a"]}  # src's topic; dbl's own /b stays open
    assert graph.peer_publish_denials("gpu_pc") == {"arm_pc": ["/b"]}
    endpoint = "tls/" + free_loopback_endpoint().split("/", 1)[1]
    arm = ZenohBus("g", "router", [endpoint], [], TLSSpec(**lab["arm_pc"]), graph.peer_publish_denials("arm_pc"))
    heard: list[str] = []
    arm.subscribe("/**", lambda env: heard.append(env.topic))
    gpu = ZenohBus("g", "router", [], [endpoint], TLSSpec(**lab["gpu_pc"]))
    try:
        publishers = [gpu.publisher(t) for t in ("/a", "/b", "/status")]
        wait_for(lambda: all(p.matched() for p in publishers), 5.0)
        for _ in range(10):
            for publisher in publishers:
                publisher.put(b"x")
            time.sleep(0.05)
        assert wait_for(lambda: heard.count("/b") >= 5 and heard.count("/status") >= 5, 3.0), heard
        assert "/a" not in heard  # gpu_pc posing as src: dropped at arm_pc's router
    finally:
        gpu.close()
        arm.close()


def test_only_an_authenticated_endpoint_may_face_the_network_unasked(tmp_path):
    from deploy.transport import BusError

    from tests.helpers import lab_certificates

    tls = lab_certificates(tmp_path / "lab", ("arm_pc",))["arm_pc"]
    data = chain(tmp_path / "sink.txt")
    with socket.socket() as s:
        s.bind(("0.0.0.0", 0))
        port = s.getsockname()[1]
    data["hosts"] = {"local": {"listen": [f"tcp/0.0.0.0:{port}"]}}
    with pytest.raises(BusError, match="authenticates nobody|--insecure"):
        ProcessLauncher(graph_from_dict(data), "local")
    data["hosts"] = {"local": {"listen": [f"tls/0.0.0.0:{port}"]}}
    with pytest.raises(ConfigError, match="certificates"):
        graph_from_dict(data)
    data["hosts"]["local"]["tls"] = tls
    launcher = ProcessLauncher(graph_from_dict(data), "local")  # mutual TLS: no --insecure needed
    launcher.bus.close()


def test_startup_barrier_waits_for_the_nodes_of_every_host(tmp_path):
    """A host's supervisor releases its nodes (starts beating) only once the other host's nodes have beaten too."""
    from core.messages import Heartbeat
    from deploy.codec import codec_for
    from deploy.graph import HEARTBEAT_TOPIC
    from deploy.launcher import Supervisor
    from deploy.runner import SUPERVISOR_PREFIX
    from deploy.transport import LocalBus

    data = chain(tmp_path / "sink.txt")
    data["hosts"] = {"arm_pc": {"listen": ["tcp/127.0.0.1:7447"]}, "gpu_pc": {"connect": ["tcp/127.0.0.1:7447"]}}
    for name in ("src", "sink"):
        data["nodes"][name]["host"] = "arm_pc"
    data["nodes"]["dbl"]["host"] = "gpu_pc"
    bus = LocalBus()
    supervisor = Supervisor(graph_from_dict(data), bus, host="arm_pc")
    codec, released = codec_for(Heartbeat), threading.Event()
    bus.subscribe(HEARTBEAT_TOPIC, lambda env: codec.decode(env.payload).node.startswith(SUPERVISOR_PREFIX)
                  and released.set())
    beats = bus.publisher(HEARTBEAT_TOPIC)
    beating = {"src", "sink"}  # this host's nodes are up; the other host's is still loading
    done = threading.Event()

    def beat():
        while not done.is_set():
            for node in sorted(beating):
                beats.put(codec.encode(Heartbeat(time.time_ns(), node, 1, 1)))
            time.sleep(0.05)

    threads = [threading.Thread(target=beat), threading.Thread(target=lambda: supervisor.supervise([], 3.0))]
    for t in threads:
        t.start()
    try:
        assert not released.wait(1.0)
        beating.add("dbl")
        assert released.wait(2.0)
    finally:
        done.set()
        supervisor.request_stop()
        for t in threads:
            t.join(10)


def test_dead_node_triggers_safe_stop(tmp_path):
    sink = tmp_path / "sink.txt"
    graph = graph_from_dict(chain(sink, count=10_000, rate=50.0))
    launcher = ProcessLauncher(graph)

    def kill_source():
        if wait_for(lambda: len(values(sink)) >= 5, 60.0):
            src = next(w for w in launcher.workers if w.name == "src")
            os.kill(src.popen.pid, signal.SIGKILL)

    killer = threading.Thread(target=kill_source)
    killer.start()
    result = launcher.run(duration_s=90.0)
    killer.join()
    assert result.reason in ("node_died", "heartbeat_lost")
    events = [(e.event, e.node) for e in result.events]
    assert (result.reason, "src") in events and "safe_stop" in [e for e, _ in events]
    assert any(line.startswith("safe_stop") for line in values(sink))  # the sink (a driver) was told to stop


def test_node_exception_is_reported_and_stops_the_graph(tmp_path):
    sink = tmp_path / "sink.txt"
    result = ThreadLauncher(graph_from_dict(chain(sink, count=100, crash_after=3))).run(duration_s=10.0)
    assert result.reason == "node_failed"
    failed = [e for e in result.events if e.event == "node_failed"]
    assert failed and failed[0].node == "src" and "crashed on purpose" in failed[0].message


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux scheduling calls")
def test_node_thread_gets_its_priority_and_cores_or_a_warning(tmp_path):
    out = tmp_path / "sched.txt"
    graph = graph_from_dict({"name": f"t{os.getpid()}", "nodes": {"control": {
        "class": "tests.graph_nodes.SchedulingProbe", "params": {"path": str(out)}, "rate_hz": 10.0,
        "realtime_priority": 20, "cpus": [0]}}})
    result = ThreadLauncher(graph).run(duration_s=0.5)
    cpus, policy = out.read_text().split(" ", 1)
    warned = [e for e in result.events if e.event == "scheduling"]
    if warned:  # no rtprio here (not root, no limits.conf entry): the node says so and runs on
        assert "could not set priority 20" in warned[0].message
    else:
        assert int(policy) == os.SCHED_FIFO
    assert cpus == "[0]"
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # only the node's own thread changed


def test_node_process_gets_its_environment(tmp_path):
    def probe(path, env, process=""):
        return {"class": "tests.graph_nodes.EnvProbe", "params": {"path": str(path), "variable": "TRO_TEST_VALUE"},
                "env": env, "process": process}

    nodes = {"a": probe(tmp_path / "a.txt", {"TRO_TEST_VALUE": "1"}), "b": probe(tmp_path / "b.txt", {})}
    result = ProcessLauncher(graph_from_dict({"name": f"t{os.getpid()}", "nodes": nodes})).run(duration_s=1.0)
    assert result.ok and (tmp_path / "a.txt").read_text() == "1" and (tmp_path / "b.txt").read_text() == "<unset>"
    assert result.signal is None  # stopped by its duration
    clash = {"a": probe(tmp_path / "a.txt", {"TRO_TEST_VALUE": "1"}, "p"), "b": probe(tmp_path / "b.txt", {"TRO_TEST_VALUE": "2"}, "p")}
    with pytest.raises(ConfigError, match=r"nodes\.b\.env\.TRO_TEST_VALUE.*conflicts with '1' from node a"):
        graph_from_dict({"name": "t", "nodes": clash})


def _descendants(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find child processes")
def test_sigint_stops_everything_quickly(tmp_path):
    sink = tmp_path / "sink.txt"
    graph_file = tmp_path / "graph.yaml"
    graph_file.write_text(yaml.safe_dump(chain(sink, count=100_000, rate=50.0)))
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", "--graph", str(graph_file),
                             "--log", str(tmp_path / "run.mcap")], cwd=REPO)
    try:
        assert wait_for(lambda: len(values(sink)) >= 5, 90.0), "graph did not come up"
        children = _descendants(proc.pid)
        assert len(children) == 4  # recorder, src, dbl, sink
        start = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
        elapsed = time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    assert elapsed < 5.0
    assert not [c for c in children if _alive(c)]


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find child processes")
def test_the_signal_that_stopped_a_graph_is_told_to_its_caller(tmp_path):
    """A caller that runs graph after graph (a benchmark) stops at Ctrl-C instead of counting the run it cut."""
    sink = tmp_path / "sink.txt"
    graph_file = tmp_path / "graph.yaml"
    graph_file.write_text(yaml.safe_dump(chain(sink, count=100_000, rate=50.0)))
    script = ("import sys; from deploy.graph import load_graph; from deploy.launcher import ProcessLauncher; "
              "r = ProcessLauncher(load_graph(sys.argv[1])).run(); print(r.reason, r.signal)")
    proc = subprocess.Popen([sys.executable, "-c", script, str(graph_file)], cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        assert wait_for(lambda: len(values(sink)) >= 5, 90.0), "graph did not come up"
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert out.split() == ["requested", str(int(signal.SIGTERM))]


def test_grouped_nodes_share_a_process(tmp_path):
    data = chain(tmp_path / "s.txt")
    for name in ("dbl", "sink"):
        data["nodes"][name]["process"] = "work"
    graph = graph_from_dict(data)
    assert graph.processes() == {"src": ["src"], "work": ["dbl", "sink"]}
    assert replace(graph, nodes={}).processes() == {}


def test_estop_from_the_command_line_stops_the_graph(tmp_path):
    from deploy.cli import main as deploy
    from deploy.transport import free_loopback_endpoint

    sink = tmp_path / "sink.txt"
    data = chain(sink, count=100_000, rate=50.0)
    data["hosts"] = {"local": {"listen": [free_loopback_endpoint()]}}
    graph_file = tmp_path / "graph.yaml"
    graph_file.write_text(yaml.safe_dump(data))
    launcher = ProcessLauncher(graph_from_dict(data))
    results = {}
    runner = threading.Thread(target=lambda: results.update(result=launcher.run(duration_s=90.0)))
    runner.start()
    assert wait_for(lambda: len(values(sink)) >= 5, 60.0)
    assert deploy(["estop", "--graph", str(graph_file), "--reason", "operator"]) == 0
    runner.join(30)
    result = results["result"]
    assert result.reason == "estop" and any(e.event == "estop" and e.message == "operator" for e in result.events)
    assert any(line == "safe_stop operator" for line in values(sink))  # the drivers were told directly
    assert any(e.event == "estop_received" for e in result.events)  # the acknowledgement deploy estop waited for
    data["hosts"] = {"local": {"listen": ["tcp/127.0.0.1:0"]}}
    graph_file.write_text(yaml.safe_dump(data))
    assert deploy(["estop", "--graph", str(graph_file)]) == 2  # an ephemeral port cannot be reached


def test_estop_says_when_no_graph_runs_or_no_supervisor_answers(tmp_path, capsys):
    """Nothing on the graph's port: a clear error, no traceback. A stranger's router on the port (it takes the
    SafeStop, and nothing acts on it): not reported as sent, but as unacknowledged."""
    from deploy.cli import main as deploy
    from deploy.transport import ZenohBus, free_loopback_endpoint

    endpoint = free_loopback_endpoint()
    data = chain(tmp_path / "sink.txt")
    data["hosts"] = {"local": {"listen": [endpoint]}}
    graph_file = tmp_path / "graph.yaml"
    graph_file.write_text(yaml.safe_dump(data))
    assert deploy(["estop", "--graph", str(graph_file)]) == 1
    assert "is running: nothing listens at" in capsys.readouterr().err
    taken = []
    impostor = ZenohBus(data["name"], "router", [endpoint], [])
    impostor.subscribe("/safety/stop", lambda env: taken.append(env))
    try:
        assert deploy(["estop", "--graph", str(graph_file)]) == 1
    finally:
        impostor.close()
    err = capsys.readouterr().err
    assert taken and "no supervisor" in err and "hardware e-stop" in err


def test_run_on_a_taken_port_says_so_without_a_traceback(tmp_path, capsys):
    from deploy.cli import main as deploy
    from deploy.transport import ZenohBus, free_loopback_endpoint

    endpoint = free_loopback_endpoint()
    data = chain(tmp_path / "sink.txt")
    data["hosts"] = {"local": {"listen": [endpoint]}}
    graph_file = tmp_path / "graph.yaml"
    graph_file.write_text(yaml.safe_dump(data))
    squatter = ZenohBus("other", "router", [endpoint], [])
    try:
        assert deploy(["run", "--graph", str(graph_file), "--no-log", "--duration", "1"]) == 2
    finally:
        squatter.close()
    assert f"cannot listen on {endpoint} (in use" in capsys.readouterr().err


def test_the_bus_is_private_by_default_and_refuses_the_network_unasked(tmp_path, monkeypatch):
    import os
    import socket as socket_module
    import stat

    from deploy.transport import BusError, resolve_endpoint, runtime_dir

    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    launcher = ProcessLauncher(graph_from_dict(chain(tmp_path / "sink.txt")))
    try:
        assert launcher.endpoint.startswith(f"unixsock-stream/{tmp_path}/tro-deploy/")
        folder = runtime_dir()
        info = folder.stat()
        assert info.st_uid == os.getuid() and stat.S_IMODE(info.st_mode) == 0o700
    finally:
        launcher.bus.close()
    folder.chmod(0o755)  # a folder others may enter is not private
    with pytest.raises(BusError, match="not private"):
        runtime_dir()
    folder.chmod(0o700)
    stale = folder / "g.sock"  # left by a run that died: nobody accepts on it
    with socket_module.socket(socket_module.AF_UNIX, socket_module.SOCK_STREAM) as s:
        s.bind(str(stale))
    assert stale.exists() and resolve_endpoint("private:fixed", "g") == f"unixsock-stream/{stale}"
    assert not stale.exists()
    data = chain(tmp_path / "sink.txt")
    data["hosts"] = {"local": {"listen": ["tcp/0.0.0.0:7999"]}}
    with pytest.raises(BusError, match="authenticates nobody"):
        ProcessLauncher(graph_from_dict(data))


def test_a_router_outlives_clients_that_come_and_go_without_growing():
    """Node processes publishing depth-sized frames (600 kB) connect to this process's router and leave, four
    rounds of three: the router's memory stays flat and no process maps one of Zenoh's shared-memory files
    (/dev/shm, which outlived them). (With Zenoh's implicit shared memory on, each client's 16 MiB pool stayed
    mapped in the router: +19 MiB per client.)"""
    import psutil

    from deploy.transport import ZenohBus, resolve_endpoint

    def zenoh_segments() -> list[str]:  # Zenoh's shared-memory files (other /dev/shm users, e.g. semaphores, aside)
        return [line for line in Path("/proc/self/maps").read_text().splitlines() if "/dev/shm/" in line and ".zenoh" in line]

    client = ("import sys, time\nsys.path.insert(0, sys.argv[2])\nfrom deploy.transport import ZenohBus\n"
              "bus = ZenohBus('g', 'client', [], [sys.argv[1]])\npub = bus.publisher('/camera/depth')\n"
              "for _ in range(20):\n    pub.put(bytes(614400)); time.sleep(0.01)\ntime.sleep(0.3)\n"
              "shared = [l for l in open('/proc/self/maps') if '/dev/shm/' in l and '.zenoh' in l]\n"
              "bus.close(); sys.exit(3 if shared else 0)\n")
    endpoint = resolve_endpoint("private", "g")
    router = ZenohBus("g", "router", [endpoint], [])
    heard: list[int] = []
    router.subscribe("/camera/depth", lambda env: heard.append(len(env.payload)))
    me, rss = psutil.Process(), []
    try:
        for _ in range(4):
            clients = [subprocess.Popen([sys.executable, "-c", client, endpoint, str(REPO)]) for _ in range(3)]
            assert all(c.wait(60) == 0 for c in clients)
            rss.append(me.memory_info().rss)
            assert not zenoh_segments()
    finally:
        router.close()
    assert len(heard) >= 200 and set(heard) == {614400}
    # the first round settles the router's own buffers; nine clients more may not add a third of one old pool
    assert rss[-1] - rss[0] < 6 * 2**20, [f"{r / 2**20:.0f} MiB" for r in rss]
