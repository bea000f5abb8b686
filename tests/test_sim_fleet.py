"""The fleet: 20 generic mobile bases in the fleet hall (scenario fleet_20, tms_fleet.launch).

ROS-free checks of the generated world, scenarios, seeds and profiles first; then the scale test:
the whole system in fast mode, a request every 0.5 s (wall) for 15 s (30 s under make faults) --
moves to free goals and to the stations, random moves, a mix of robot_id 0 (the system chooses)
and named robots, some with priorities -- and then:

* every accepted run reaches a final state (none lost), failures carry a message;
* every robot ran at least one run (the queues keep moving);
* runs of one robot never overlap, and each robot started its queued runs by priority, then
  arrival;
* no base touched anything (the simulator's contact count) and no two footprints met (VICON).

The throughput and latencies seen are printed (``-s``); they are not asserted.
"""
from __future__ import annotations

import collections
import math
import random
import threading
import time

import pytest
from figures import count
from rosutil import wait_for
from tms_system import StatusLog, TmsSystem

N = 20
# wall seconds of arrivals: 15 under make test (30 requests, the 24 named cover all 20 bases),
# 30 under make faults (60 requests)
ARRIVALS_S = count(15.0, 30.0)
PERIOD_S = 0.5  # wall seconds between two requests
DRAIN_S = 150.0  # wall bound for the runs still queued when the arrivals stop
FIRST_ID = 2101
FOOT = 0.45  # base footprint, square [m]
GOAL_TASK0 = 8100  # explicit-goal tasks written for the test: 8100 ...
FINAL = ("succeeded", "aborted", "preempted")
PLACES = (6101, 6102, 6103, 6104, 6111, 6112, 6113, 6114)


# ===================================================================== ROS-free


def test_generated_files_are_up_to_date():
    """sim_worlds/ holds exactly what tms_sim.fleet generates (world, scenarios, seeds)."""
    from tms_sim import fleet

    assert fleet.main(["--check"]) == 0


def test_world_scenarios_and_seeds_agree():
    from tms_db.seed import load_seed
    from tms_db.store import approach_poses, capabilities_of
    from tms_sim import fleet
    from tms_sim.spec import load_scenario, load_world, sim_worlds_dir

    world = load_world("fleet_hall")
    assert world.room.size == (20.0, 14.0)
    assert [r.name for r in world.robots][:3] == ["base_01", "base_02", "base_03"]
    assert {r.id for r in world.robots} == set(range(FIRST_ID, FIRST_ID + fleet.MAX_ROBOTS))
    for n in (20, 50):
        sc = load_scenario(f"fleet_{n}", world)
        assert len(sc.robots) == n and sc.rates["vicon"] == 25.0
        rows = load_seed(str(sim_worlds_dir() / "seeds" / f"fleet_{n}.yaml"))
        defs = {r["definition"]["id"]: r["definition"] for r in rows}
        robots = [d for d in defs.values() if d["type"] == "robot"]
        assert sorted(d["name"] for d in robots) == sorted(sc.robots)
        for d in robots:
            assert capabilities_of(d["etcdata"]) == frozenset({9001, 9006, 9007})
        for pid in PLACES:
            poses = approach_poses(defs[pid]["etcdata"])
            assert set(poses) == set(sc.robots)
        assert {8001, 8005, 8010, 8011} <= set(defs) and 9001 in defs


def test_start_and_approach_poses_are_free_on_the_map():
    """Every start pose and every slot fits a base on robot planning's map of the hall, and
    start poses keep more than a base's width between robots."""
    from tms_rp.grid_map import load_room
    from tms_rp.planner import Footprint
    from tms_sim import fleet
    from tms_sim.spec import load_scenario

    room = load_room("fleet_hall")
    fp = Footprint(FOOT, FOOT)
    grid = fp.grid(room.grid(0.0))
    sc = load_scenario("fleet_50")
    starts = list(sc.robots.values())
    for pose in starts:
        assert grid.footprint_free(*pose, FOOT, FOOT, 0.3), pose
    gaps = [math.dist(a[:2], b[:2]) for i, a in enumerate(starts) for b in starts[i + 1:]]
    assert min(gaps) > FOOT * math.sqrt(2) + 0.5
    for s in fleet.stations():
        slots = {fleet.approach_pose(s, i) for i in range(fleet.MAX_ROBOTS)}
        assert len(slots) == fleet.SLOTS
        for pose in slots:
            assert grid.footprint_free(*pose, FOOT, FOOT, 0.1), (s["name"], pose)


def test_bad_scenario_rates_are_refused(tmp_path):
    from tms_sim.spec import SpecError, load_scenario

    bad = tmp_path / "bad.yaml"
    bad.write_text("world: fleet_hall\nrates: {vicon: -5}\nrobots: {base_01: [3, 2, 0]}\n")
    with pytest.raises(SpecError, match=r"rates.vicon: -5 must lie in 0..10000"):
        load_scenario(str(bad))
    bad.write_text("world: fleet_hall\nrates: {tf: 5}\nrobots: {base_01: [3, 2, 0]}\n")
    with pytest.raises(SpecError, match=r"rates: unknown field\(s\) tf"):
        load_scenario(str(bad))


def test_profiles_and_controllers_of_the_fleet():
    from tms_rc.node import ConfigError, base_robots
    from tms_rp.node import BaseRc, controller_for, scenario_profiles
    from tms_rp.robots import UnknownRobot, by_name, profile

    profiles, world = scenario_profiles("fleet_20")
    assert sorted(profiles) == list(range(FIRST_ID, FIRST_ID + N))
    assert world.endswith("fleet_hall.yaml")
    base = profiles[2107]
    assert (base.name, base.length, base.width, base.holonomic) == ("base_07", FOOT, FOOT, False)
    assert base.can(9001) and base.can(9006) and not base.can(9002)
    assert profile(2107) == base and by_name("base_07") == base
    assert isinstance(controller_for(base, 5.0), BaseRc)
    with pytest.raises(UnknownRobot, match="fleet's bases 2101..2199"):
        profile(2300)
    assert [n for n, _ in base_robots("", "fleet_20")] == [f"base_{i:02d}" for i in
                                                           range(1, N + 1)]
    assert base_robots("base_03, base_04", "fleet_20") == [("base_03", False),
                                                          ("base_04", False)]
    with pytest.raises(ConfigError, match="base_99 not in scenario fleet_20"):
        base_robots(["base_99"], "fleet_20")
    with pytest.raises(ConfigError, match="no bare mobile base"):
        base_robots("", "default")


def test_twenty_bases_drive_at_once_without_contact():
    """The simulator carries the fleet: every base driving and turning for 5 s sim, none
    touches anything, and each has moved."""
    from tms_sim.world import SimWorld

    with SimWorld(scenario="fleet_20", rate=100) as w:
        start = {r: w.base_pose(r) for r in w.robot_names}
        for k in range(500):
            if k % 10 == 0:
                for r in w.robot_names:
                    w.set_cmd_vel(r, 0.4, 0.0, 0.3)
            w.step()
        assert w.contact_events == 0
        for r in w.robot_names:
            assert math.dist(w.base_pose(r)[:2], start[r][:2]) > 0.5, r
            assert w.joint_state(r) == ([], [], [], [])


# ===================================================================== the scale test


class FleetWatch:
    """The bases' VICON poses, the smallest footprint gap between any two (checked every
    0.1 s wall on the latest poses) and the simulator's status."""

    def __init__(self, rospy, names: dict[int, str]) -> None:
        from geometry_msgs.msg import TransformStamped

        from tms_msg_sim.msg import SimStatus

        self.lock = threading.Lock()
        self.poses: dict[int, tuple[float, float, float]] = {}
        self.status = None
        self.first_status = None
        self.min_gap = math.inf
        self.closest: tuple = ()
        self.subs = [rospy.Subscriber("/tms_sim/status", SimStatus, self._on_status)]
        for rid, name in names.items():
            self.subs.append(rospy.Subscriber(f"/vicon/{name}/{name}", TransformStamped,
                                              self._on_vicon, callback_args=rid, queue_size=1))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._gaps, daemon=True)
        self._thread.start()

    def _on_status(self, msg) -> None:
        with self.lock:
            self.status = msg
            self.first_status = self.first_status or msg

    def _on_vicon(self, msg, rid: int) -> None:
        t, q = msg.transform.translation, msg.transform.rotation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        with self.lock:
            self.poses[rid] = (t.x, t.y, yaw)

    def _gaps(self) -> None:
        from tms_rp.grid_map import Rect

        while not self._stop.wait(0.1):
            with self.lock:
                poses = dict(self.poses)
            items = sorted(poses.items())
            for i, (a, pa) in enumerate(items):
                for b, pb in items[i + 1:]:
                    if math.dist(pa[:2], pb[:2]) > FOOT * math.sqrt(2) + 0.3:
                        continue  # the footprints cannot be within 0.3 m
                    gap = Rect(*pa, FOOT, FOOT).distance_to_polygon(
                        Rect(*pb, FOOT, FOOT).polygon())
                    with self.lock:
                        if gap < self.min_gap:
                            self.min_gap, self.closest = gap, (a, b, pa, pb)

    def pose(self, rid: int) -> tuple[float, float, float] | None:
        with self.lock:
            return self.poses.get(rid)

    def all_poses(self) -> dict[int, tuple[float, float, float]]:
        with self.lock:
            return dict(self.poses)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for s in self.subs:
            s.unregister()


def goal_candidates() -> list[tuple[float, float, float]]:
    """Explicit goals spread over the hall's open floor, each with 0.7 m around the base free
    of furniture and walls."""
    from tms_rp.grid_map import load_room
    from tms_rp.planner import Footprint

    grid = Footprint(FOOT, FOOT).grid(load_room("fleet_hall").grid(0.0))
    rng = random.Random(7)
    out = []
    for x in (2.3, 4.0, 5.5, 8.0, 9.5, 12.0, 13.5, 16.0, 17.7):
        for y in (1.0, 2.5, 4.0, 5.9, 8.1, 10.0, 11.5, 13.0):
            yaw = rng.choice((0.0, math.pi / 2, math.pi, -math.pi / 2))
            if grid.footprint_free(x, y, yaw, FOOT, FOOT, 0.7) and 0.7 < y < 13.3:
                out.append((x, y, yaw))
    return out


def write_tasks(rospy, tasks: dict[int, str], timeout: float = 20.0) -> None:
    """Task definitions (id -> subtask string) into the DB in one message; waits until the
    reader has the last of them."""
    from tms_msg_db.msg import Tmsdb, TmsdbStamped
    from tms_msg_db.srv import TmsdbGetData

    pub = rospy.Publisher("tms_db_data", TmsdbStamped, queue_size=10)
    reader = rospy.ServiceProxy("/tms_db_reader", TmsdbGetData)
    wait_for(lambda: pub.get_num_connections() > 0, 10, what="the DB's tms_db_data")
    msg = TmsdbStamped(tmsdb=[Tmsdb(id=tid + 100000, type="task", name=f"goto_{tid}",
                                    etcdata=rpn) for tid, rpn in tasks.items()])

    def stored() -> bool:
        pub.publish(msg)
        return all(reader(Tmsdb(id=tid + 100000)).tmsdb for tid in tasks)

    wait_for(stored, timeout, interval=0.5, what=f"{len(tasks)} tasks stored in the DB")
    pub.unregister()


@pytest.fixture(scope="module")
def fleet(rospy_node, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fleet")
    system = TmsSystem(tmp, "--launch", "tms_fleet.launch", "--no-record",
                       "scenario:=fleet_20", "realtime:=false").start(timeout=60)
    names = {FIRST_ID + i: f"base_{i + 1:02d}" for i in range(N)}
    watch = None
    try:
        from tms_msg_db.msg import Tmsdb
        from tms_msg_db.srv import TmsdbGetData

        # the bringup has no ready check of its own for this launch file: every service, and
        # the DB holding every base's VICON pose
        for srv in ("/tms_ts_master", "/rp_cmd", "/tms_rp/estimate", "/tms_db_reader",
                    *(f"/{n}/tms_rc_pmove" for n in names.values())):
            rospy_node.wait_for_service(srv, timeout=60)
        reader = rospy_node.ServiceProxy("/tms_db_reader", TmsdbGetData)
        wait_for(lambda: all(reader(Tmsdb(id=rid, sensor=3001)).tmsdb for rid in names), 60,
                 interval=0.2, what="every base's VICON pose in the DB")
        watch = FleetWatch(rospy_node, names)
        wait_for(lambda: watch.status is not None and len(watch.all_poses()) == N, 30,
                 what="the simulator's status and every base's VICON")
        goals = goal_candidates()
        write_tasks(rospy_node, {GOAL_TASK0 + k: f"9001$-1${x:.3f}${y:.3f}${th:.4f} +"
                                 for k, (x, y, th) in enumerate(goals)})
        log = StatusLog(rospy_node)
        log.wait_connected()
        yield system, watch, log, names, goals
    finally:
        if watch is not None:
            watch.close()
        system.stop()
        # the parameters the launch left (whole node namespaces, /use_sim_time) are dropped at
        # the module's end by conftest's fixture


class Requests:
    """Picks each request: a task, its goal (free now, not the goal of a run still going) and a
    robot (0 every fifth request), and keeps what was sent."""

    def __init__(self, watch: FleetWatch, names: dict[int, str], goals, seed: int = 1) -> None:
        from tms_sim import fleet

        self.watch, self.names, self.goals = watch, names, goals
        self.rng = random.Random(seed)
        self.slots = {(pid, rid): fleet.approach_pose(s, rid - FIRST_ID)
                      for s in fleet.stations() for pid in [s["id"]] for rid in names}
        self.lock = threading.Lock()
        self.reserved: dict[int, tuple[float, float]] = {}  # run id -> goal
        self.sent: list[dict] = []
        self.rejected: list[dict] = []

    def _free(self, xy: tuple[float, float], skip: int = 0) -> bool:
        poses = self.watch.all_poses()
        if any(math.dist(xy, p[:2]) < 1.0 for rid, p in poses.items() if rid != skip):
            return False
        with self.lock:
            return all(math.dist(xy, g) >= 1.0 for g in self.reserved.values())

    def pick(self, i: int) -> dict:
        """Every fifth request leaves the robot to the system (a free goal anywhere: each
        such request costs an estimate per robot); the others name the robots in turn: a
        station slot of theirs (30 %), a free goal among the nearer ones (55 %), a random
        move (15 %)."""
        rng = self.rng
        robot = 0 if i % 5 == 0 else FIRST_ID + (i - i // 5 - 1) % N
        req = {"robot_id": robot, "priority": rng.choice((0, 0, 0, 1, 2)), "goal": None}
        kind = rng.random()
        here = self.watch.pose(robot) if robot else None
        if here is not None and kind < 0.3:  # a station, at this robot's free slot there
            near = sorted(PLACES, key=lambda p: math.dist(self.slots[(p, robot)][:2], here[:2]))
            for pid in rng.sample(near[:4], 4):
                x, y, _ = self.slots[(pid, robot)]
                if self._free((x, y), skip=robot):
                    return {**req, "task_id": 8010, "place_id": pid, "goal": (x, y)}
        if kind < 0.85:
            order = list(range(len(self.goals)))
            rng.shuffle(order)
            if here is not None:  # a named robot goes to one of the nearer goals
                order = sorted(order, key=lambda k: math.dist(self.goals[k][:2], here[:2]))
                order = rng.sample(order[:12], 12) + order[12:]
            for k in order:
                x, y, _ = self.goals[k]
                if self._free((x, y)):
                    return {**req, "task_id": GOAL_TASK0 + k, "goal": (x, y)}
        return {**req, "task_id": 8011}  # wander: random_move with sensing

    def send(self, proxy, i: int, t_due: float) -> None:
        req = self.pick(i)
        t0 = time.perf_counter()
        resp = proxy(rostime=0, task_id=req["task_id"], robot_id=req["robot_id"],
                     place_id=req.get("place_id", 0), priority=req["priority"])
        out = {**req, "t_due": t_due, "t0": t0, "t1": time.perf_counter(),
               "run_id": resp.run_id, "robot": resp.robot_id, "message": resp.message}
        with self.lock:
            if resp.result == 1:
                self.sent.append(out)
                if req["goal"] is not None:
                    self.reserved[resp.run_id] = req["goal"]
            else:
                self.rejected.append(out)

    def release_ended(self, log: StatusLog) -> None:
        """A goal stays reserved until its robot has left it: another run of that robot has
        started after the goal's run ended."""
        with self.lock:
            robot_of = {s["run_id"]: s["robot"] for s in self.sent}
            runs = collections.defaultdict(list)
            for s in self.sent:
                runs[s["robot"]].append(s["run_id"])
            for r in list(self.reserved):
                end = first_stamp(log, r, FINAL)
                if end is None:
                    continue
                started = (first_stamp(log, q, ("running",)) for q in runs[robot_of[r]])
                if any(t is not None and t > end for t in started):
                    del self.reserved[r]


def pct(values, q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))] if values else math.nan


def first_stamp(log: StatusLog, run_id: int, states) -> float | None:
    with log.cond:
        for msg in log.status.get(run_id, []):
            if msg.state in states:
                return msg.header.stamp.to_sec()
    return None


@pytest.mark.timeout(420)
@pytest.mark.load
def test_fleet_keeps_every_queue_moving(fleet, rospy_node):
    from tms_msg_ts.srv import ts_req

    system, watch, log, names, goals = fleet
    requests = Requests(watch, names, goals)
    status0 = watch.status
    # requests go out on schedule from their own threads (an answer may take seconds while
    # the scheduler asks every robot for an estimate, and requests are accepted one at a
    # time); at most 16 wait for their answer
    slots = threading.Semaphore(16)
    threads = []
    t_start = time.perf_counter()
    i = 0
    while (t_due := t_start + i * PERIOD_S) < t_start + ARRIVALS_S:
        time.sleep(max(0.0, t_due - time.perf_counter()))
        requests.release_ended(log)
        slots.acquire()

        def one(i=i, t_due=t_due):
            try:
                proxy = rospy_node.ServiceProxy("/tms_ts_master", ts_req)
                requests.send(proxy, i, t_due)
            finally:
                slots.release()

        threads.append(threading.Thread(target=one, daemon=True))
        threads[-1].start()
        i += 1
    for t in threads:
        t.join(30)
    t_arrivals = time.perf_counter()
    sent, rejected = list(requests.sent), list(requests.rejected)
    # every accepted run ends, in bounded time (a run still queued or running is lost)
    deadline = time.perf_counter() + DRAIN_S
    finals = {}
    for s in sent:
        try:
            finals[s["run_id"]] = log.final(s["run_id"], timeout=max(1.0, deadline -
                                                                     time.perf_counter()))
        except TimeoutError as exc:
            finals[s["run_id"]] = exc
    t_end = time.perf_counter()
    status1 = watch.status

    lost = {r: str(f) for r, f in finals.items() if isinstance(f, Exception)}
    ended = {r: f for r, f in finals.items() if not isinstance(f, Exception)}
    states = collections.Counter(f.state for f in ended.values())
    runs_of = collections.defaultdict(list)
    for s in sent:
        runs_of[s["robot"]].append(s)
    # ---- what was seen (not asserted: the machine is shared and noisy)
    sim_s = status1.sim_time - status0.sim_time
    wall_s = t_end - t_start
    e2e = [log.end_time(r) - s["t0"] for s in sent for r in [s["run_id"]] if log.end_time(r)]
    accept = [s["t1"] - s["t0"] for s in sent + rejected]
    accept0 = [s["t1"] - s["t0"] for s in sent + rejected if s["robot_id"] == 0]
    waits, services = [], []
    for r in ended:
        q, run, fin = (first_stamp(log, r, ("queued",)), first_stamp(log, r, ("running",)),
                       first_stamp(log, r, FINAL))
        if q is not None and run is not None:
            waits.append(run - q)
        if run is not None and fin is not None:
            services.append(fin - run)
    fails = collections.Counter(f.message[:100] for f in ended.values()
                                if f.state != "succeeded")
    print(f"\nfleet of {N}: {len(sent) + len(rejected)} requests in {t_arrivals - t_start:.0f} s "
          f"wall, {len(sent)} accepted ({sum(1 for s in sent if s['robot_id'] == 0)} chosen by "
          f"the system), {len(rejected)} rejected; {dict(states)}")
    print(f"  {sim_s:.0f} s sim in {wall_s:.0f} s wall (RTF {sim_s / wall_s:.2f}); "
          f"throughput {len(ended) / wall_s * 60:.1f} runs/min wall, "
          f"{len(ended) / sim_s * 60:.1f} runs/min sim")
    print(f"  accept p50 {pct(accept, .5) * 1e3:.0f} ms p99 {pct(accept, .99) * 1e3:.0f} ms; "
          f"robot_id 0: p50 {pct(accept0, .5) * 1e3:.0f} ms p99 {pct(accept0, .99) * 1e3:.0f} ms")
    print(f"  queue wait p50 {pct(waits, .5):.1f} s p90 {pct(waits, .9):.1f} s sim; run "
          f"p50 {pct(services, .5):.1f} s p90 {pct(services, .9):.1f} s sim; request to end "
          f"p50 {pct(e2e, .5):.1f} s p90 {pct(e2e, .9):.1f} s wall")
    print(f"  runs per robot {sorted(len(v) for v in runs_of.values())}; closest footprints "
          f"{watch.min_gap:.3f} m; contact events {status1.contact_events}")
    for m, c in fails.most_common(8):
        print(f"  {c} x {m}")
    for r in rejected[:3]:
        print(f"  rejected: {r['message'][:200]}")

    # ---- none lost, every failure and rejection says why
    assert not lost, lost
    assert all(f.message for f in ended.values() if f.state != "succeeded")
    assert all(r["message"] for r in rejected)
    # ---- every robot ran at least one run, and runs ended successfully as a rule
    ran = {f.robot_id for f in ended.values()}
    assert ran == set(names), f"robots that ran nothing: {sorted(set(names) - ran)}"
    assert states["succeeded"] > len(ended) / 2, dict(states)
    # ---- one run at a time per robot, started by priority, then arrival
    for rid, runs in runs_of.items():
        spans = []
        for s in runs:
            r = s["run_id"]
            start, end = first_stamp(log, r, ("running",)), first_stamp(log, r, FINAL)
            queued = first_stamp(log, r, ("queued",))
            if start is not None:
                spans.append((start, end, r, s["priority"], queued))
        spans.sort()
        for (_, end_a, ra, _, _), (start_b, _, rb, _, _) in zip(spans, spans[1:], strict=False):
            assert start_b >= end_a, f"{names[rid]}: run {rb} started before run {ra} ended"
        for start, _, r, prio, _ in spans:
            for _, _, q, qprio, qqueued in spans:
                q_start = next(sp[0] for sp in spans if sp[2] == q)
                if q == r or qqueued is None or not qqueued < start < q_start:
                    continue  # q was not waiting on this robot when r started
                assert (qprio, -q) <= (prio, -r), (
                    f"{names[rid]}: run {r} (priority {prio}) started while run {q} "
                    f"(priority {qprio}, earlier: {q < r}) was waiting")
    # ---- no base touched anything, no two footprints met
    assert status1.contact_events == status0.contact_events, list(status1.contacts)
    assert watch.min_gap > 0.0, watch.closest
