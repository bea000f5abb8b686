"""The emitted script behaves like the in-process machine; the scheduler survives a missing DB."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest
from doubles.rp_double import RpCmdDouble
from rosutil import rosrun, stop_process, wait_for
from tms_system import request

from tms_ts import builder, emitter, rpn

NAMES = {9001: "move", 9002: "grasp", 9003: "give", 9006: "random_move", 9007: "sensing"}
BINDINGS = {"oid": 7001.0, "uid": 1001.0, "rid": 2002.0}
CASES = {
    "get_object": ("9001$oid 9002$oid + 9003$uid +", {}),
    "patrol": ("9001$rid 9006$oid 9007$oid | +", {}),
    "grasp_fails": ("9001$oid 9002$oid + 9003$uid +", {9002: "object slipped"}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_emitted_script_runs_like_the_in_process_machine(rospy_node, tmp_path, case):
    text, fail = CASES[case]
    service = f"/rp_cmd_emit_{case}"
    tree = rpn.bind(rpn.parse(text), BINDINGS)
    rp = RpCmdDouble(service, fail=fail)
    try:
        outcome = builder.build(tree, 2002, NAMES, service_name=service).sm.execute()
        in_process = [(c.command, c.robot_id, list(c.arg)) for c in rp.calls]
        rp.clear()
        script = tmp_path / "script.py"
        script.write_text(emitter.emit(tree, 2002, NAMES, service_name=service))
        proc = subprocess.run([sys.executable, str(script)], env=dict(os.environ),
                              capture_output=True, text=True, timeout=60)
        from_script = [(c.command, c.robot_id, list(c.arg)) for c in rp.calls]
    finally:
        rp.shutdown()
    if case == "patrol":  # the parallel pair may start in either order, both after the move
        assert from_script[0] == in_process[0] == (9001, 2002, [2002.0])
        assert sorted(from_script[1:]) == sorted(in_process[1:])
        assert {c[0] for c in in_process[1:]} == {9006, 9007}
    else:
        assert from_script == in_process
    assert outcome in proc.stdout
    assert proc.returncode == (0 if outcome == "succeeded" else 1)
    assert outcome == ("aborted" if fail else "succeeded")


def test_database_not_reachable_is_rejected_and_scheduler_keeps_serving(rospy_node, tmp_path):
    ts = rosrun("tms_ts", "tms_ts_master", params={"db_timeout": 0.5,
                                                   "artifact_dir": tmp_path / "artifacts"},
                log=tmp_path / "ts.log")
    db = None
    try:
        resp = request(rospy_node, 8005, 2002, 7001)
        assert resp.result == 0 and "database not reachable" in resp.message, resp.message
        assert "tms_db" in resp.message  # the service that does not answer
        db = rosrun("tms_db", "tms_db_manager", params={"db_path": tmp_path / "db.sqlite"},
                    log=tmp_path / "db.log")
        rospy_node.wait_for_service("/tms_db_reader", timeout=20)
        rp = RpCmdDouble("/rp_cmd")
        try:
            resp = request(rospy_node, 8005, 2002, 7001)
            assert resp.result == 1, resp.message
            wait_for(lambda: len(rp.calls) == 1, 20, what="the rp_cmd call of the good request")
        finally:
            rp.shutdown()
    finally:
        stop_process(ts)
        if db is not None:
            stop_process(db)
