"""Load on the task scheduler over real ROS: many runs in a row and a burst of requests.

The real DB node (tms_db_manager, SQLite, journal on) and the real tms_ts_master run as processes
of their own; robot planning (rp_cmd, tms_rp/estimate, tms_rp/stop) is served by the doubles in
this process. Counts come from tests/figures.py: small under ``make test``, full (10 000 runs,
1 000 requests) under ``make faults``.

* Runs in a row: an instant rp_cmd, a one-subtask task, a bounded number of runs in flight;
  every run succeeds on the status topic and in the journal, run ids are contiguous, and the
  scheduler's and the DB's memory, threads, fds and TCP connections stay flat after a warm-up.
* Burst: every request is sent at once from 32 client threads for two robots with random
  priorities; each gets an answer (accepted with a run id, or rejected with a reason), every
  accepted run ends in the journal, and each robot's runs that were waiting together start in
  priority order, then arrival.
"""
from __future__ import annotations

import os
import random
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor, wait

import figures
import pytest
from doubles.rp_double import RpCmdDouble, RpEstimateDouble, RpStopDouble
from loadrun import RunTracker, Usage, listen_overflows, node_pid, usage, wait_journalled
from rosutil import rosrun, stop_process, wait_for

from tms_ts.service_state import MAX_IDLE_PER_SERVICE

pytestmark = pytest.mark.load

A, B = 2002, 2006
CHIPSTAR, USER, NO_SUCH_OBJECT = 7001, 1001, 7999
TS_NODE, DB_NODE = "tms_ts_master", "tms_db_manager"
WARM_UP = 200          # runs before the baseline is taken (lazy threads, pools, caches)
IN_FLIGHT = 8          # runs sent ahead of the oldest unfinished one
CLIENTS = 32           # client threads of the burst, each with its own persistent connection
# flatness bounds after the warm-up: a leak of a thread, fd or connection a run shows at once;
# RSS is allowed allocator noise, not KBs a run (20 MB over 9 800 runs is 2 KB a run)
MAX_EXTRA = 3
MAX_RSS_GROWTH_MB = 20.0
# tms_ts's idle connections to robot planning: rp_cmd, tms_rp/estimate, tms_rp/stop
POOL_BOUND = 3 * MAX_IDLE_PER_SERVICE


def _advertised(rospy, name: str) -> bool:
    try:
        rospy.wait_for_service(name, timeout=0.2)
        return True
    except rospy.ROSException:
        return False


@pytest.fixture(scope="module")
def system(rospy_node, tmp_path_factory):
    """DB node + tms_ts_master (real processes) and robot planning's doubles in this process."""
    rospy = rospy_node
    tmp = tmp_path_factory.mktemp("load")
    params = {DB_NODE: {"db_path": tmp / "db.sqlite"},
              TS_NODE: {"artifact_dir": tmp / "artifacts", "service_wait_timeout": 2.0}}
    procs = []
    rp = stop = est = None
    try:
        procs.append(rosrun("tms_db", DB_NODE, name=DB_NODE, params=params[DB_NODE],
                            log=tmp / "db.log"))
        rospy.wait_for_service("/tms_db/journal_read", timeout=20)
        rp = RpCmdDouble("/rp_cmd")
        stop = RpStopDouble("/tms_rp/stop")
        est = RpEstimateDouble("/tms_rp/estimate", costs={A: (1.0, 1.0), B: (1.0, 1.0)})
        procs.append(rosrun("tms_ts", TS_NODE, name=TS_NODE, params=params[TS_NODE],
                            log=tmp / "ts.log"))
        wait_for(lambda: _advertised(rospy, "/tms_ts_master"), 30, what="tms_ts_master")
        yield {"rp": rp, "tmp": tmp, "ts_pid": node_pid(TS_NODE), "db_pid": node_pid(DB_NODE)}
    finally:
        for proc in reversed(procs):
            stop_process(proc)
        for double in (rp, stop, est):
            if double is not None:
                double.shutdown()
        # private params stay on the shared master: later nodes of these names must not see them
        for node, values in params.items():
            for name in values:
                if rospy.has_param(f"/{node}/{name}"):
                    rospy.delete_param(f"/{node}/{name}")


@pytest.fixture
def tracker(rospy_node, system):
    t = RunTracker(rospy_node)
    t.wait_connected()
    yield t
    t.close()


def settled(pid: int, timeout: float = 5.0) -> Usage:
    """The process's usage once its threads and fds stop changing (short-lived threads of the
    last runs, a connection closing): the same counts 0.3 s apart, bounded. Connections to
    this process (robot planning's doubles) are counted as ``pooled``."""
    deadline = time.monotonic() + timeout
    last = usage(pid, pool_peer=os.getpid())
    while time.monotonic() < deadline:
        time.sleep(0.3)
        now = usage(pid, pool_peer=os.getpid())
        if (now.threads, now.fds, now.sockets) == (last.threads, last.fds, last.sockets):
            return now
        last = now
    return last


def assert_flat(what: str, base: Usage, end: Usage, pool_bound: int = 0) -> None:
    """Threads, fds and connections within MAX_EXTRA of the baseline, RSS within its bound.

    Connections to robot planning come from tms_ts's pools, which keep up to
    MAX_IDLE_PER_SERVICE idle connections a service, as many as were ever used at once: they
    are held to that bound, and everything else to the baseline."""
    def counts(u: Usage) -> dict[str, int]:
        return {"threads": u.threads, "fds (not pooled)": u.fds - u.pooled,
                "sockets (not pooled)": u.sockets - u.pooled,
                "established (not pooled)": u.tcp_established - u.pooled,
                "close_wait": u.tcp_close_wait, "inbound": u.tcp_inbound}
    b, e = counts(base), counts(end)
    for name in b:
        assert e[name] <= b[name] + MAX_EXTRA, f"{what}: {name} grew from {b[name]} to {e[name]}"
    assert end.pooled <= max(base.pooled, pool_bound), \
        f"{what}: {end.pooled} pooled connections to robot planning (bound {pool_bound})"
    growth = end.rss_mb - base.rss_mb
    assert growth < MAX_RSS_GROWTH_MB, \
        f"{what}: RSS grew {growth:.1f} MB ({base.rss_mb:.1f} -> {end.rss_mb:.1f} MB)"


def test_runs_in_a_row_none_lost_and_resources_flat(rospy_node, system, tracker):
    from tms_msg_ts.srv import ts_req

    n = figures.count(1000, 10000)
    marks = sorted({WARM_UP, min(1000, n), n})
    ts_pid, db_pid = system["ts_pid"], system["db_pid"]
    rp = system["rp"]
    rp.delay, rp.responder = 0.0, None
    proxy = rospy_node.ServiceProxy("/tms_ts_master", ts_req, persistent=True)
    ids: list[int] = []
    pending: deque[int] = deque()
    bad: list[tuple[int, str, str]] = []
    at: dict[int, tuple[Usage, Usage]] = {}
    t_warm = t_end = 0.0

    def retire(run_ids: list[int]) -> None:
        tracker.wait_ended(run_ids, timeout=60)
        for i, seen in ((i, tracker.runs[i]) for i in run_ids):
            if seen.state != "succeeded" or seen.finals != 1:
                bad.append((i, seen.state, f"{seen.finals} final statuses: {seen.message}"))
        tracker.forget(run_ids)

    try:
        for k in range(1, n + 1):
            if len(pending) >= IN_FLIGHT:
                retire([pending.popleft()])
            resp = proxy(task_id=8005, robot_id=A, object_id=CHIPSTAR)
            assert resp.result == 1 and resp.run_id > 0, f"request {k} rejected: {resp.message}"
            ids.append(resp.run_id)
            pending.append(resp.run_id)
            if k in marks:
                retire(list(pending))
                pending.clear()
                rp.clear()  # the double's own record of calls is not what is measured
                # the journal writer has caught up too: the last run is stored as ended
                wait_journalled(rospy_node, [ids[-1]], timeout=30)
                at[k] = (settled(ts_pid), settled(db_pid))
                if k == WARM_UP:
                    t_warm = time.perf_counter()
                if k == n:
                    t_end = time.perf_counter()
    finally:
        proxy.close()

    assert not bad, f"{len(bad)} runs did not end succeeded exactly once: {bad[:10]}"
    assert ids == list(range(ids[0], ids[0] + n)), "run ids are not unique and contiguous"
    rows = wait_journalled(rospy_node, ids, timeout=60)
    not_ok = [(i, r.state, r.message) for i, r in rows.items() if r.state != "succeeded"]
    assert not not_ok, f"journal: {len(not_ok)} runs not succeeded: {not_ok[:10]}"

    (ts0, db0), (ts_end, db_end) = at[WARM_UP], at[n]
    ts_1000 = at[min(1000, n)][0]
    runs_per_s = (n - WARM_UP) / max(1e-9, t_end - t_warm)
    figures.record(
        "load", f"{n} runs in a row", runs=n, lost=0, runs_per_s=round(runs_per_s, 1),
        rss_mb_warm=round(ts0.rss_mb, 1), rss_mb_1000=round(ts_1000.rss_mb, 1),
        rss_mb_end=round(ts_end.rss_mb, 1), threads=f"{ts0.threads}->{ts_end.threads}",
        fds=f"{ts0.fds}->{ts_end.fds}", sockets=f"{ts0.sockets}->{ts_end.sockets}",
        pooled=f"{ts0.pooled}->{ts_end.pooled}",
        db_rss_mb=f"{db0.rss_mb:.1f}->{db_end.rss_mb:.1f}",
        db_threads=f"{db0.threads}->{db_end.threads}", db_fds=f"{db0.fds}->{db_end.fds}")
    print(f"\n{n} runs in a row: {runs_per_s:.1f} runs/s after the warm-up")
    for k in marks:
        print(f"  after {k:5d}: ts {at[k][0]}\n               db {at[k][1]}")
    assert_flat("tms_ts_master", ts0, ts_end, POOL_BOUND)
    assert_flat("tms_db_manager", db0, db_end)


def test_burst_of_requests_all_answered_none_lost_drained_by_priority(
        rospy_node, system, tracker):
    from tms_msg_ts.srv import ts_req

    n = figures.count(300, 1000)
    rng = random.Random(6)
    # (robot, priority, object): one in twenty names an object the DB does not have
    plan = [(rng.choice((A, B)), rng.randint(0, 4),
             NO_SUCH_OBJECT if rng.random() < 0.05 else CHIPSTAR) for _ in range(n)]
    ts_pid = system["ts_pid"]
    rp = system["rp"]
    # Robot A's runs wait at rp_cmd until every request is answered, robot B's until half are:
    # after its release each robot drains with requests still arriving (B) or all queued (A).
    hold = {A: threading.Event(), B: threading.Event()}
    released: dict[int, float] = {}
    warm_up(rospy_node, tracker, 20)  # threads started once, at the first runs, are no leak
    rp.clear()
    rp.delay = 0.005
    rp.responder = lambda req: hold[req.robot_id].wait(120) and None  # then the default
    base = settled(ts_pid)
    overflows = -listen_overflows()

    local = threading.local()
    proxies = []
    lock = threading.Lock()
    answered = [0]

    def send(i: int):
        proxy = getattr(local, "proxy", None)
        first = proxy is None
        if first:
            proxy = local.proxy = rospy_node.ServiceProxy("/tms_ts_master", ts_req,
                                                          persistent=True)
            with lock:
                proxies.append(proxy)
        robot, priority, obj = plan[i]
        sent = time.perf_counter()
        resp = proxy(task_id=8001, robot_id=robot, object_id=obj, user_id=USER,
                     priority=priority)
        got = time.perf_counter()
        with lock:
            answered[0] += 1
            if answered[0] == n // 2:
                released[B] = time.perf_counter()
                hold[B].set()
        return sent, got, resp, first

    t0 = time.perf_counter()
    pool = ThreadPoolExecutor(CLIENTS, thread_name_prefix="load_client")
    try:
        futures = [pool.submit(send, i) for i in range(n)]
        done, not_done = wait(futures, timeout=120)
        assert not not_done, f"{len(not_done)} of {n} requests got no response within 120 s"
        released[A] = time.perf_counter()
        hold[A].set()
        overflows += listen_overflows()
        t_answered = released[A]
        results = [f.result() for f in futures]
    finally:
        hold[A].set()
        hold[B].set()
        pool.shutdown(wait=True)
        for proxy in proxies:
            proxy.close()
    rp.responder, rp.delay = None, 0.0

    # every request answered: accepted with a run id, or rejected with a reason
    accepted: dict[int, int] = {}  # run id -> request index
    rejected = []
    for i, (_, _, resp, _) in enumerate(results):
        robot, _, obj = plan[i]
        if obj == NO_SUCH_OBJECT:
            assert resp.result == 0 and str(NO_SUCH_OBJECT) in resp.message, \
                f"request {i} named object {NO_SUCH_OBJECT}: {resp.result} {resp.message!r}"
        if resp.result == 1:
            assert resp.run_id > 0 and resp.run_id not in accepted and resp.robot_id == robot, \
                f"request {i}: accepted as run {resp.run_id} on robot {resp.robot_id}"
            accepted[resp.run_id] = i
        else:
            assert resp.result == 0 and resp.run_id == 0 and resp.message.strip(), \
                f"request {i}: result {resp.result}, run {resp.run_id}, {resp.message!r}"
            rejected.append((i, resp.message))
    unexpected = [(i, m) for i, m in rejected if plan[i][2] != NO_SUCH_OBJECT]
    assert not unexpected, f"{len(unexpected)} good requests rejected: {unexpected[:5]}"

    # none lost: every accepted run ends succeeded, on the topic (once) and in the journal
    ids = sorted(accepted)
    tracker.wait_ended(ids, timeout=120)
    t_drained = max(tracker.runs[i].ended_at for i in ids)
    seen = tracker.snapshot()
    not_ok = [(i, seen[i].state, seen[i].finals, seen[i].message) for i in ids
              if seen[i].state != "succeeded" or seen[i].finals != 1]
    assert not not_ok, f"{len(not_ok)} runs did not end succeeded exactly once: {not_ok[:10]}"
    rows = wait_journalled(rospy_node, ids, timeout=60)
    not_ok = [(i, r.state, r.message) for i, r in rows.items() if r.state != "succeeded"]
    assert not not_ok, f"journal: {len(not_ok)} runs not succeeded: {not_ok[:10]}"

    # drained in priority order, then arrival, among the runs that waited together
    checked: dict[int, int] = {}
    wrong: list[str] = []
    for robot in (A, B):
        order = sorted((i for i in ids if plan[accepted[i]][0] == robot),
                       key=lambda i: seen[i].running)
        pairs, errors = priority_order_errors(order, seen, accepted, results, released[robot])
        checked[robot] = pairs
        wrong += [f"robot {robot}: {e}" for e in errors]
    assert not wrong, f"{len(wrong)} runs started out of order: {wrong[:5]}"
    assert all(checked.values()), f"no runs waited together (pairs checked: {checked})"

    # a client's first request also opens its connection: rospy's TCPROS server listens
    # with a backlog of 5, so in a burst of new connections some wait for a SYN retry (1 s)
    latency = [got - sent for sent, got, _, _ in results]
    later = [v for v, r in zip(latency, results, strict=True) if not r[3]]
    # the burst's client connections and their server threads are gone again in tms_ts
    # (outgoing pooled connections, e.g. to tms_rp/estimate, stay: they are bounded pools)
    last: list[Usage] = [base]

    def closed() -> Usage | None:
        u = last[0] = settled(ts_pid)
        ok = (u.tcp_inbound <= base.tcp_inbound + MAX_EXTRA
              and u.threads <= base.threads + MAX_EXTRA)
        return u if ok else None

    try:
        after = wait_for(closed, 20, interval=0.2,
                         what="the burst's client connections closed in tms_ts_master")
    except TimeoutError as exc:
        raise AssertionError(f"{exc}: before the burst {base}, now {last[0]}") from None
    figures.record(
        "load", f"{n} requests at once", requests=n, accepted=len(accepted),
        rejected=len(rejected), lost=0, burst_s=round(t_answered - t0, 2),
        drain_s=round(t_drained - t_answered, 2), p99_response_ms=round(pct(latency, .99), 1),
        p50_response_ms=round(pct(latency, .5), 1), listen_overflows=overflows,
        order_pairs_checked=sum(checked.values()), threads=f"{base.threads}->{after.threads}",
        inbound=f"{base.tcp_inbound}->{after.tcp_inbound}")
    print(f"\n{n} requests at once: {len(accepted)} accepted, {len(rejected)} rejected, "
          f"answered in {t_answered - t0:.2f} s, drained {t_drained - t_answered:.2f} s later; "
          f"response p50 {pct(latency, .5):.1f} ms, p99 {pct(latency, .99):.1f} ms "
          f"(not first of a connection: {pct(later, .99):.1f} ms), listen overflows "
          f"{overflows}; order pairs checked {checked}\n  ts before {base}\n  ts after  {after}")
    assert_flat("tms_ts_master after the burst", base, after, POOL_BOUND)


def warm_up(rospy, tracker: RunTracker, runs: int) -> None:
    """``runs`` fetches, alternating robots, one at a time; each must succeed."""
    from tms_msg_ts.srv import ts_req

    proxy = rospy.ServiceProxy("/tms_ts_master", ts_req, persistent=True)
    try:
        for k in range(runs):
            resp = proxy(task_id=8001, robot_id=(A, B)[k % 2], object_id=CHIPSTAR,
                         user_id=USER)
            assert resp.result == 1, f"warm-up request rejected: {resp.message}"
            tracker.wait_ended([resp.run_id], timeout=30)
            assert tracker.runs[resp.run_id].state == "succeeded", tracker.runs[resp.run_id]
            tracker.forget([resp.run_id])
    finally:
        proxy.close()


def pct(values: list[float], q: float) -> float:
    """The ``q`` quantile of ``values`` in ms (nearest rank)."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] * 1e3 if ordered else 0.0


def priority_order_errors(order: list[int], seen: dict, accepted: dict[int, int],
                          results: list, released: float) -> tuple[int, list[str]]:
    """Check one robot's start order; returns (pairs checked, errors).

    ``order`` is the robot's runs by start. When run Y (the k-th, k >= 2) was taken from the
    queue, run X starting after it surely waited already if X's first status was published
    before the start of the run before Y (X was queued before that run even began), or X was
    answered before the robot's release (every start after the first comes after it). Then
    Y must have the higher priority, or the same and X not surely earlier (X answered before
    Y was sent).
    """
    pairs, errors = 0, []
    for k in range(1, len(order)):
        y, w = order[k], order[k - 1]
        y_sent = results[accepted[y]][0]
        for x in order[k + 1:]:
            x_got = results[accepted[x]][1]
            if not (seen[x].first < seen[w].running or x_got < released):
                continue
            pairs += 1
            py, px = seen[y].priority, seen[x].priority
            if px > py or (px == py and x_got < y_sent):
                errors.append(f"run {y} (priority {py}) started before run {x} (priority "
                              f"{px}{', answered before it was sent' if px == py else ''}), "
                              "which was waiting")
    return pairs, errors
