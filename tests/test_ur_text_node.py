"""tms_ur_text: a sentence on /tms_ur/request_text becomes a run of the real task scheduler."""
from __future__ import annotations

import queue

import pytest
from doubles.rp_double import RpCmdDouble
from rosutil import wait_for
from tms_system import StatusLog, TmsSystem


@pytest.fixture(scope="module")
def system(rospy_node, tmp_path_factory):
    sys_ = TmsSystem(tmp_path_factory.mktemp("tms_ur")).start()
    yield sys_
    sys_.stop()


@pytest.fixture(scope="module")
def talk(system, rospy_node):
    from std_msgs.msg import String

    answers: queue.Queue = queue.Queue()
    sub = rospy_node.Subscriber("/tms_ur/response", String, lambda m: answers.put(m.data))
    pub = rospy_node.Publisher("/tms_ur/request_text", String, queue_size=10)
    wait_for(lambda: pub.get_num_connections() > 0 and sub.get_num_connections() > 0, 20,
             what="tms_ur_text on its topics")

    def say(text: str) -> str:
        pub.publish(String(data=text))
        return answers.get(timeout=20)
    yield say
    sub.unregister()
    pub.unregister()


def test_sentence_runs_the_task(rospy_node, talk):
    rp = RpCmdDouble("/rp_cmd")
    log = StatusLog(rospy_node)
    try:
        log.wait_connected()
        answer = talk("SmartPalV，私にチップスターを持ってきて")
        assert answer.startswith("accepted as run "), answer
        run_id = int(answer.split()[3].rstrip(":"))
        assert log.final(run_id).state == "succeeded"
        assert [(c.command, c.robot_id, list(c.arg)) for c in rp.calls] == [
            (9001, 2002, [7001.0]), (9002, 2002, [7001.0]), (9003, 2002, [1001.0])]
    finally:
        log.close()
        rp.shutdown()


def test_unresolvable_sentence_is_answered_and_node_keeps_serving(talk):
    answer = talk("SmartPalV, bring me the banana")
    assert answer.startswith("not understood") and "banana" in answer, answer
    assert talk("KXP, bring me the chipstar").startswith("accepted as run ")
