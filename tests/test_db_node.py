"""tms_db_manager over ROS: reader conventions, writes on tms_db_data, errors, DbClient, the
journal services and JournalClient (SQLite; one round trip on PostgreSQL)."""
from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import time

import pytest
from rosutil import rosrun, stop_process, wait_for

from tms_db.client import DbClient, DbError, DbUnavailable, JournalClient, remote_error
from tms_msg_db.msg import JournalEntry, Tmsdb, TmsdbStamped
from tms_msg_db.srv import JournalRead, JournalWrite, TmsdbGetData

pytest_plugins = ["pgserver"]

START_TIMEOUT = 30.0  # generous bound for a cold rospy start on a loaded machine


def start_node(rospy, db_path, log, service="tms_db_reader", name="tms_db_manager",
               db_url=None):
    # a node name of its own per start so a restart never races the old registration
    params = {"db_url": db_url} if db_url else {"db_path": str(db_path)}
    proc = rosrun("tms_db", "tms_db_manager", name=name, params=params, log=log)
    try:
        rospy.wait_for_service(service, timeout=START_TIMEOUT)
    except rospy.ROSException:
        stop_process(proc)
        raise AssertionError(f"tms_db_manager did not serve {service}; log:\n"
                             f"{log.read_text(errors='replace')}") from None
    return proc


def all_stopped(pid):
    """Every thread of process ``pid`` is stopped (state T)."""
    states = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/stat") as f:
            states.append(f.read().rsplit(")", 1)[1].split()[0])
    return all(st in ("T", "t") for st in states)


@pytest.fixture(scope="module")
def db_node(rospy_node, tmp_path_factory):
    base = tmp_path_factory.mktemp("tms_db_node")
    log = base / "node.log"
    proc = start_node(rospy_node, base / "ros_home" / "tms.sqlite", log)
    yield proc, log, base
    stop_process(proc)


@pytest.fixture(scope="module")
def reader(db_node, rospy_node):
    proxy = rospy_node.ServiceProxy("tms_db_reader", TmsdbGetData, persistent=True)
    yield lambda **f: list(proxy(Tmsdb(**f)).tmsdb)
    proxy.close()


@pytest.fixture(scope="module")
def publisher(db_node, rospy_node):
    pub = rospy_node.Publisher("tms_db_data", TmsdbStamped, queue_size=100)
    wait_for(lambda: pub.get_num_connections() > 0, 10.0, what="tms_db_data subscriber")
    yield pub
    pub.unregister()


def publish(pub, *records):
    pub.publish(TmsdbStamped(tmsdb=[Tmsdb(**r) for r in records]))


def test_db_file_created_and_start_logged(db_node):
    proc, log, base = db_node
    assert (base / "ros_home" / "tms.sqlite").is_file()
    text = wait_for(lambda: "definitions synced" in log.read_text(errors="replace")
                    and log.read_text(errors="replace"), 10.0, what="start log line")
    assert str(base / "ros_home" / "tms.sqlite") in text
    assert "seed.yaml" in text and "current states seeded" in text
    assert "engine sqlite" in text and "journal: 0 runs (0 unfinished), max run id 0" in text


def test_reader_conventions(reader):
    [task] = reader(id=108001)
    assert (task.id, task.type, task.name) == (8001, "task", "get_object")
    assert task.etcdata == "9001$oid 9002$oid + 9003$uid +"
    [chip] = reader(id=7001)
    assert (chip.place, chip.state, chip.name) == (6010, 1, "chipstar_red")
    assert [r.id for r in reader(name="SmartPalV")] == [2002]
    assert [r.id for r in reader(name="チップスター")] == [7001]
    assert [r.name for r in reader(type="subtask")] == [
        "move", "grasp", "give", "open", "close", "random_move", "sensing"]
    assert 7001 in [r.id for r in reader(place=6010)]
    assert reader(id=2002, sensor=3002) == []


def test_bad_query_gets_service_exception_and_node_keeps_serving(rospy_node, reader):
    for fields, needle in [({"id": 42}, "42 out of range"), ({}, "empty query"),
                           ({"type": "spaceship"}, "unknown type 'spaceship'")]:
        with pytest.raises(rospy_node.ServiceException) as err:
            reader(**fields)
        assert needle in str(err.value)
    assert reader(id=108005)[0].etcdata == "9001$oid +"


def test_write_on_topic_then_read_back(publisher, reader):
    publish(publisher, {"id": 6019, "sensor": 3001, "x": 2.75, "y": 2.25, "ry": 0.3})
    row = wait_for(lambda: reader(id=6019, sensor=3001), 10.0, what="wagon pose from vicon")[0]
    assert (row.x, row.y, row.ry, row.name, row.type) == (2.75, 2.25, 0.3, "wagon", "furniture")
    assert row.time.endswith("Z")
    assert [r.sensor for r in reader(id=6019)] == [3001, 0]


def test_bad_write_rejected_whole_and_node_still_serving(db_node, publisher, reader):
    _, log, _ = db_node
    before = reader(id=7002)
    publish(publisher, {"id": 7002, "state": 2, "place": 2006},
            {"id": 2006, "x": math.nan})
    # messages from one publisher are handled in order: once this marker is stored, the bad batch
    # before it has been handled too
    publish(publisher, {"id": 6020, "sensor": 3005, "x": 1.25})
    wait_for(lambda: reader(id=6020, sensor=3005), 10.0, what="marker write")
    assert reader(id=7002) == before
    text = wait_for(lambda: "rejected a batch" in log.read_text(errors="replace")
                    and log.read_text(errors="replace"), 10.0, what="rejection warning")
    assert "record 1 (id 2006)" in text and "'x' = nan is not finite" in text


def test_definition_write_on_topic_adds_a_task(publisher, reader):
    rpn = "9001$oid 9002$oid + 9003$uid +"
    publish(publisher, {"id": 108006, "name": "bring_tea", "etcdata": rpn, "note": "tea please"})
    [row] = wait_for(lambda: reader(id=108006), 10.0, what="new task definition")
    assert (row.type, row.name) == ("task", "bring_tea")
    assert [r.id for r in reader(name="Tea Please")] == [8006]


def _cut_and_heal(publisher, reader, x: float) -> None:
    """Close the writer's connection at the publisher's end; its next write must be stored."""
    publish(publisher, {"id": 6019, "sensor": 3005, "x": x - 1.0})
    wait_for(lambda: reader(id=6019, sensor=3005) and reader(id=6019, sensor=3005)[0].x == x - 1,
             10.0, what="a write before the cut")
    for conn in list(publisher.impl.connections):  # the link ends at the publisher's side
        conn.close()
    wait_for(lambda: publisher.get_num_connections() == 0, 5.0, what="the link closed")

    def stored() -> bool:
        publish(publisher, {"id": 6019, "sensor": 3005, "x": x})
        rows = reader(id=6019, sensor=3005)
        return bool(rows) and rows[0].x == x

    wait_for(stored, 20.0, interval=0.2, what="a write after the link was made again")


def test_a_writer_whose_connection_ended_is_connected_again(db_node, publisher, reader):
    """rospy's subscriber never connects again to a publisher whose connection ended (seen in
    a bringup: two publisher updates racing left the DB without sensing). The DB node finds
    publishers of tms_db_data without a connection to it and subscribes again."""
    _, log, _ = db_node
    _cut_and_heal(publisher, reader, 2.5)
    text = log.read_text(errors="replace")
    assert "no connection from" in text and "connecting again" in text, text[-2000:]


def test_link_checks_go_on_past_a_publisher_that_answers_garbage(rospy_node, db_node,
                                                                 publisher, reader):
    """A registered publisher whose address answers with something that is not HTTP (a port
    reused by another server) is skipped; the check keeps running and still heals a writer."""
    import socket
    import threading
    import xmlrpc.client

    import rosgraph

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def serve() -> None:
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                conn.recv(4096)
                conn.sendall(b"not http at all\r\n\r\n")

    threading.Thread(target=serve, daemon=True).start()
    master = xmlrpc.client.ServerProxy(rosgraph.get_master_uri())
    fake, api = "/garbage_writer", f"http://127.0.0.1:{port}/"
    code, msg, _ = master.registerPublisher(fake, "/tms_db_data", "tms_msg_db/TmsdbStamped", api)
    assert code == 1, msg
    try:
        time.sleep(3 * 2.0)  # a few of the DB's link checks see it
        _cut_and_heal(publisher, reader, 4.5)
    finally:
        master.unregisterPublisher(fake, "/tms_db_data", api)
        server.close()


def test_db_client(db_node):
    client = DbClient()
    try:
        task = client.definition(8002)
        assert task.etcdata == "9001$rid 9006$oid 9007$oid | +"
        assert client.definition(8999) is None
        assert client.current(7001).place == 6010
        assert client.current(2002, 3002) is None
        assert [r.id for r in client.by_type("robot")] == [2002, 2006]
        assert [r.id for r in client.by_name("chipstar")] == [7001]
        with pytest.raises(DbError) as err:
            client.read(id=123)
        assert str(err.value).startswith("id 123 out of range")  # no rospy prefix
        with pytest.raises(DbError) as err:
            client.by_type("ロボット")
        assert str(err.value).startswith("unknown type 'ロボット'")
        with pytest.raises(DbError, match="unknown Tmsdb field"):
            client.read(colour="red")
        with pytest.raises(DbError, match="query cannot be sent"):
            client.read(id="2002")  # not an int32
        assert client.definition(8001).name == "get_object"  # still usable after errors
    finally:
        client.close()


def test_db_client_unavailable_within_its_bound(rospy_node):
    client = DbClient("tms_db_reader_nobody_serves", timeout=0.3)
    with pytest.raises(DbUnavailable) as err:
        client.definition(8001)
    assert str(err.value) == "tms_db_reader_nobody_serves not available within 0.3 s"


def test_restart_keeps_state_and_client_reconnects(rospy_node, tmp_path):
    service = "tms_db_restart/tms_db_reader"
    db, log = tmp_path / "tms.sqlite", tmp_path / "node.log"
    # a namespace of its own so it does not clash with the module's node
    env_ns = os.environ.get("ROS_NAMESPACE")
    os.environ["ROS_NAMESPACE"] = "tms_db_restart"
    try:
        proc = start_node(rospy_node, db, log, service=service)
        client = DbClient(service)
        pub = rospy_node.Publisher("tms_db_restart/tms_db_data", TmsdbStamped, queue_size=10)
        try:
            wait_for(lambda: pub.get_num_connections() > 0, 10.0, what="subscriber")
            publish(pub, {"id": 2002, "sensor": 3001, "x": 3.5, "y": 2.5})
            wait_for(lambda: client.current(2002, 3001), 10.0, what="robot pose")
            stop_process(proc)
            proc = start_node(rospy_node, db, log, service=service)
            row = client.current(2002)  # the old connection is gone: one reconnect
            assert (row.sensor, row.x, row.y) == (3001, 3.5, 2.5)
            assert client.current(7001).place == 6010
            # a frozen server: the call on the open connection is bounded by call_timeout
            client.call_timeout = 0.5
            os.killpg(proc.pid, signal.SIGSTOP)
            # a busy machine may let a thread of the node answer before the stop reaches it
            wait_for(lambda: all_stopped(proc.pid), 10.0, what="the node to be stopped")
            try:
                with pytest.raises(DbUnavailable, match="did not answer within 0.5 s"):
                    client.current(7001)
            finally:
                os.killpg(proc.pid, signal.SIGCONT)
            assert client.current(7001).place == 6010  # and it reconnects afterwards
        finally:
            pub.unregister()
            client.close()
            stop_process(proc)
    finally:
        if env_ns is None:
            os.environ.pop("ROS_NAMESPACE", None)
        else:
            os.environ["ROS_NAMESPACE"] = env_ns


# ----------------------------------------------------------------- the journal services

@contextlib.contextmanager
def namespace(ns):
    """Start nodes in ``ns`` (a namespace of their own, apart from the module's node)."""
    old = os.environ.get("ROS_NAMESPACE")
    os.environ["ROS_NAMESPACE"] = ns
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("ROS_NAMESPACE", None)
        else:
            os.environ["ROS_NAMESPACE"] = old


def journal_client(ns="", **kw):
    prefix = f"{ns}/" if ns else ""
    return JournalClient(write_service=f"{prefix}tms_db/journal_write",
                         read_service=f"{prefix}tms_db/journal_read", **kw)


REQUEST = json.dumps({"task_id": 8001, "robot_id": 2002, "object_id": 7001, "user_id": 1001})


def test_journal_round_trip_with_the_client(db_node):
    client = journal_client()
    try:
        client.write([{"kind": "run", "run_id": 41, "task_id": 8001, "task_name": "get_object",
                       "robot_id": 2002, "state": "queued", "request": REQUEST, "stamp": 1.5},
                      {"kind": "event", "run_id": 41, "state": "running", "stamp": 2.0,
                       "message": "started"},
                      {"kind": "event", "run_id": 41, "label": "move", "subtask_id": 9001,
                       "arg": [7001], "stamp": 3.0, "message": "move: succeeded"}])
        runs, events, top = client.read(run_id=41, events=True)
        assert top >= 41
        [r] = runs
        assert (r["task_id"], r["task_name"], r["robot_id"], r["state"], r["request"]) == (
            8001, "get_object", 2002, "running", REQUEST)
        assert r["submitted"].endswith("Z") and r["started"] and r["ended"] == ""
        assert (r["submitted_stamp"], r["started_stamp"]) == (1.5, 2.0)
        assert [(e["kind"], e["label"], e["arg"], e["message"]) for e in events] == [
            ("event", "", [], "started"), ("event", "move", [7001.0], "move: succeeded")]
        assert [r["run_id"] for r in client.read(state="unfinished")[0]] == [41]
        # a retried batch stores nothing twice
        client.write([{"kind": "event", "run_id": 41, "label": "move", "subtask_id": 9001,
                       "arg": [7001], "stamp": 3.0, "message": "move: succeeded"}])
        assert len(client.read(run_id=41, events=True)[1]) == 2
        client.write([{"kind": "event", "run_id": 41, "state": "succeeded", "stamp": 9.0}])
        assert client.read(state="unfinished")[0] == []
        [done], _, _ = client.read(state="succeeded", robot_id=2002)
        assert (done["run_id"], done["ended_stamp"]) == (41, 9.0)
    finally:
        client.close()


def test_journal_client_rejections(db_node):
    client = journal_client()
    try:
        with pytest.raises(DbError) as err:  # checked before it is sent
            client.write([{"kind": "run", "run_id": 42}, {"kind": "run", "run_id": 0}])
        assert str(err.value).startswith("entry 1 (run 0): field 'run_id' = 0 is not a run id")
        with pytest.raises(DbError) as err:  # only the node knows which runs exist
            client.write([{"kind": "event", "run_id": 4242, "message": "orphan"}])
        assert str(err.value).startswith("entry 0 (run 4242): an event for run 4242, which was "
                                         "never created")
        with pytest.raises(DbError, match="state 'bogus' is not"):
            client.read(state="bogus")
        with pytest.raises(DbError, match="run_id -1 must be 0"):
            client.read(run_id=-1)  # checked before it is sent
        assert client.read(run_id=4242) == ([], [], client.read()[2])
    finally:
        client.close()


def test_journal_services_answer_bad_input_with_result_0(rospy_node, db_node):
    write = rospy_node.ServiceProxy("tms_db/journal_write", JournalWrite)
    read = rospy_node.ServiceProxy("tms_db/journal_read", JournalRead)
    for entries, needle in [
        ([JournalEntry(kind="bogus", run_id=1)], "entry 0 (run 1): field 'kind' = 'bogus'"),
        ([JournalEntry(kind="run", run_id=43, stamp=math.nan)], "'stamp' = nan is not finite"),
        ([JournalEntry(kind="run", run_id=43, request="not json")], "not valid JSON"),
        ([JournalEntry(kind="run", run_id=43, message="x" * 70000)], "70000 bytes long"),
        ([JournalEntry(kind="run", run_id=43),
          JournalEntry(kind="event", run_id=43, state="finished")], "entry 1 (run 43)"),
    ]:
        response = write(entries=entries)
        assert (response.result, response.stored) == (0, 0)
        assert needle in response.message, response.message
    response = read(run_id=43, state="", robot_id=0, limit=0, events=True)
    assert (response.result, list(response.runs)) == (1, [])  # nothing of the bad batches
    response = read(run_id=0, state="done", robot_id=0, limit=0, events=False)
    assert response.result == 0 and "state 'done'" in response.message
    ok = write(entries=[JournalEntry(kind="run", run_id=43, state="queued")])
    assert (ok.result, ok.stored) == (1, 1)  # still serving


def test_database_faults_are_unavailable_and_rejections_errors():
    fault = remote_error("database error: lost the connection to PostgreSQL database x")
    assert isinstance(fault, DbUnavailable) and "lost the connection" in str(fault)
    rejected = remote_error("entry 0 (run 1): field 'kind' = 'x' is neither 'run' nor 'event'")
    assert isinstance(rejected, DbError) and not isinstance(rejected, DbUnavailable)


def test_journal_client_unavailable_within_its_bound(rospy_node):
    client = JournalClient(timeout=0.3, write_service="nobody/journal_write",
                           read_service="nobody/journal_read")
    with pytest.raises(DbUnavailable, match="nobody/journal_write not available within 0.3 s"):
        client.write([{"kind": "run", "run_id": 1}])
    with pytest.raises(DbUnavailable, match="nobody/journal_read not available within 0.3 s"):
        client.read()


def test_journal_survives_a_killed_node(rospy_node, tmp_path):
    ns, db, log = "tms_db_kill", tmp_path / "tms.sqlite", tmp_path / "node.log"
    with namespace(ns):
        proc = start_node(rospy_node, db, log, service=f"{ns}/tms_db/journal_write")
        client = journal_client(ns, timeout=0.5)
        try:
            client.write([{"kind": "run", "run_id": k, "state": "queued"} for k in (1, 2, 3)])
            client.write([{"kind": "event", "run_id": 1, "state": "running", "message": "go"}])
            os.killpg(proc.pid, signal.SIGKILL)  # no clean shutdown
            proc.wait(10)
            with pytest.raises(DbUnavailable):
                client.read()
            proc = start_node(rospy_node, db, log, service=f"{ns}/tms_db/journal_write",
                              name="tms_db_manager_2")
            runs, events, top = client.read(state="unfinished", events=True)
            assert [(r["run_id"], r["state"]) for r in runs] == [(1, "running"), (2, "queued"),
                                                                 (3, "queued")]
            assert top == 3 and [e["message"] for e in events] == ["go"]
            text = log.read_text(errors="replace")
            assert "journal: 3 runs (3 unfinished), max run id 3" in text
        finally:
            client.close()
            stop_process(proc)


def test_a_signalled_node_stores_journal_writes_for_its_grace_then_exits(rospy_node,
                                                                          tmp_path):
    """SIGTERM (SIGINT is a launch's Ctrl-C, in test_faults_system): the node keeps serving
    journal writes for its grace; a writer that never pauses holds it to the bound (2 s)."""
    import sqlite3

    ns, db, log = "tms_db_grace", tmp_path / "tms.sqlite", tmp_path / "node.log"
    with namespace(ns):
        proc = start_node(rospy_node, db, log, service=f"{ns}/tms_db/journal_write")
    client = journal_client(ns, timeout=0.5)
    stored_after = 0
    try:
        client.write([{"kind": "run", "run_id": 1, "state": "running"}])
        os.killpg(proc.pid, signal.SIGTERM)
        wait_for(lambda: "SIGTERM: serving journal writes" in log.read_text(errors="replace"),
                 10.0, what="the node's grace to begin")
        for k in range(1000):  # ~0.1 s apart: never idle for the 0.5 s that would end it
            try:
                client.write([{"kind": "event", "run_id": 1, "event": "tick", "message": str(k)}])
            except DbUnavailable:
                break
            stored_after += 1
            time.sleep(0.1)
        assert proc.wait(10) == 0
    finally:
        client.close()
        stop_process(proc)
    text = log.read_text(errors="replace")
    took, _, _, writes = text.split("shutting down after a ", 1)[1].split()[:4]
    # the log counts the writes that ended within the grace; at its bound one may still be in
    # progress: it is served and stored all the same, but ends just after the count was taken
    ended = int(writes.lstrip("("))
    assert float(took) >= 2.0 and stored_after >= 1, text[-2000:]
    assert stored_after - 1 <= ended <= stored_after, text[-2000:]
    con = sqlite3.connect(db)
    try:
        n = con.execute("SELECT COUNT(*) FROM run_events WHERE event = 'tick'").fetchone()[0]
    finally:
        con.close()
    assert n == stored_after  # every write the node acknowledged in its grace is stored


def test_journal_and_reader_on_postgresql(rospy_node, pg_server, tmp_path):
    ns, log = "tms_db_pg", tmp_path / "node.log"
    url = pg_server.create_database()
    with namespace(ns):
        proc = start_node(rospy_node, None, log, service=f"{ns}/tms_db/journal_read",
                          name="tms_db_manager_pg", db_url=url)
        client, db = journal_client(ns), DbClient(f"{ns}/tms_db_reader")
        try:
            text = wait_for(lambda: "definitions synced" in log.read_text(errors="replace")
                            and log.read_text(errors="replace"), 10.0, what="start log line")
            assert f"engine postgresql, database {url};" in text
            assert db.definition(2002).etcdata == "capabilities;9001,9002,9003,9006,9007"
            assert db.definition(9007).etcdata == "deadline;15"
            client.write([{"kind": "run", "run_id": 7, "task_id": 8005, "robot_id": 2006,
                           "state": "queued", "request": REQUEST},
                          {"kind": "event", "run_id": 7, "state": "aborted",
                           "message": "scheduler restarted"}])
            [r], [e], top = client.read(run_id=7, events=True)
            assert (r["state"], r["robot_id"], r["request"], top) == ("aborted", 2006, REQUEST, 7)
            assert r["ended"] and e["message"] == "scheduler restarted"
        finally:
            client.close()
            db.close()
            stop_process(proc)
    pg_server.drop_database(url)


def test_reset_state_service_replaces_rows_and_rejects_bad_input(db_node, reader, publisher):
    from tms_db.client import reset_state

    proc, log, _ = db_node
    publish(publisher, {"id": 7006, "place": 1001, "state": 1})  # a run left it with the user
    wait_for(lambda: [(r.place, r.state) for r in reader(id=7006)][:1] == [(1001, 1)], 10.0,
             what="the write of 7006")
    resp = reset_state([7006], [{"id": 7006, "sensor": 3002, "x": 6.95, "y": 3.25, "z": 0.5,
                                 "place": 6003, "state": 1}],
                       source="/test", reason="room started over")
    assert (resp.result, resp.removed, resp.stored, resp.epoch) == (1, 1, 1, 1)
    assert "state reset 1 by /test (room started over)" in resp.message
    assert [(r.sensor, r.place, r.state) for r in reader(id=7006)] == [(3002, 6003, 1)]
    with pytest.raises(DbError) as err:  # the node's check, named; nothing changed
        reset_state([7006], [{"id": 7006, "sensor": 3002, "x": math.inf}], source="/test")
    assert "reset record 0 (id 7006): field 'x' = inf is not finite" in str(err.value)
    assert [(r.sensor, r.place) for r in reader(id=7006)] == [(3002, 6003)]
    with pytest.raises(DbUnavailable, match="nobody/reset_state not available within 0.3 s"):
        reset_state([7006], [], service="nobody/reset_state", timeout=0.3)
    assert proc.poll() is None
