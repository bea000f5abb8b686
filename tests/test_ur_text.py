"""tms_ur.text: spoken requests (English, Japanese) -> task request ids. ROS-free."""
from __future__ import annotations

import itertools
from types import SimpleNamespace

import pytest
from doubles.ur_world import WORLD

from tms_ur.text import (
    Request,
    UnresolvedRequest,
    Vocabulary,
    entity_from_record,
    normalise,
    resolve,
    task_placeholders,
)

PAPER = (8001, 2002, 7001, 1001, 0)


@pytest.fixture(scope="module")
def vocab() -> Vocabulary:
    return Vocabulary(WORLD)


def ids(req: Request) -> tuple[int, int, int, int, int]:
    return (req.task_id, req.robot_id, req.object_id, req.user_id, req.place_id)


@pytest.mark.parametrize("text", [
    "SmartPalV, bring me the chipstar",
    "SmartPalV，私にチップスターを持ってきて",          # the paper's sentence, full-width comma
    "ＳｍａｒｔＰａｌＶ，私にチップスターを持ってきて。",  # full-width Latin letters too
    "スマートパル、チップスターを取ってきて",           # no user named: the default user
    "smartpalv bring me the CHIPSTAR!!!",
    "SmartPal V: please, get me the chipstar.",
])
def test_paper_request_resolves(vocab, text):
    assert ids(resolve(text, vocab)) == PAPER


def test_explain_names_every_id(vocab):
    req = resolve("SmartPalV, bring me the chipstar", vocab)
    assert req.explain() == ("task 8001 get_object, robot 2002 smartpal5_1, "
                             "object 7001 chipstar_red, user 1001 person_1")


@pytest.mark.parametrize("text", ["KXP, please fetch chipstar_red for me",
                                  "ＫＸＰ、私にチップスター赤を持ってきて",
                                  "kxp: bring me the chipstar"])
def test_kxp_variant_changes_only_the_robot(vocab, text):
    assert ids(resolve(text, vocab)) == (8001, 2006, 7001, 1001, 0)


@pytest.mark.parametrize("robot, rid", [("smartpal5_1", 2002), ("SmartPalV", 2002),
                                        ("SmartPal V", 2002), ("SmartPal", 2002),
                                        ("スマートパル", 2002), ("kxp", 2006),
                                        ("ケーエックスピー", 2006)])
@pytest.mark.parametrize("obj, oid", [("chipstar_red", 7001), ("chipstar", 7001),
                                      ("chipstar orange", 7002), ("green tea", 7004),
                                      ("greentea_bottle", 7004)])
def test_names_and_aliases_are_equivalent(vocab, robot, rid, obj, oid):
    assert ids(resolve(f"{robot}, bring me the {obj}", vocab)) == (8001, rid, oid, 1001, 0)


def test_longest_alias_wins(vocab):
    # "chipstar" alone is chipstar_red; "chipstar orange" must not stop at the shorter alias
    assert resolve("KXP, bring me the chipstar orange", vocab).object_id == 7002
    assert resolve("KXP，チップスターオレンジを持ってきて", vocab).object_id == 7002


def test_latin_aliases_match_whole_words_only(vocab):
    # "get" (get_object) is inside "together", "go to" (simple_task) ends "embargo to":
    # neither may count as a second task
    req = resolve("Kxp, bring the chipstar together with the embargo to me", vocab)
    assert ids(req) == (8001, 2006, 7001, 1001, 0)


def test_subtask_names_are_not_request_words(vocab):
    # "move" is subtask 9001's name; "move to" is a spoken name of simple_task 8005
    req = resolve("SmartPalV, move to the shelf", vocab)
    assert (req.task_id, req.robot_id, req.object_id) == (8005, 2002, 6010)


def test_only_needed_ids_are_filled_but_named_ones_kept(vocab):
    assert ids(resolve("KXP, go to the shelf", vocab)) == (8005, 2006, 6010, 0, 0)
    # a user named though simple_task has no uid: kept
    assert resolve("KXP, go to the chipstar for me", vocab).user_id == 1001
    # a place named though get_object has no pid: kept
    assert ids(resolve("KXP, bring me the chipstar from the shelf", vocab)) == (
        8001, 2006, 7001, 1001, 6010)


def test_me_is_the_default_user(vocab):
    assert resolve("SmartPalV, bring me the chipstar", vocab, default_user=1002).user_id == 1002
    req = resolve("SmartPalV，私にチップスターを持ってきて", vocab, default_user=1002)
    assert req.user_id == 1002


def test_another_person_by_alias(vocab):
    assert ids(resolve("KXP, bring Alice the green tea", vocab)) == (8001, 2006, 7004, 1002, 0)
    assert ids(resolve("KXP，アリスにお茶を持ってきて", vocab)) == (8001, 2006, 7004, 1002, 0)


def test_ids_in_the_text_count_as_names(vocab):
    assert ids(resolve("8001 2006 7002", vocab)) == (8001, 2006, 7002, 1001, 0)


def test_unknown_object_is_named_in_the_message(vocab):
    with pytest.raises(UnresolvedRequest) as err:
        resolve("KXP, bring me the banana", vocab)
    assert err.value.part == "object"
    msg = str(err.value)
    assert "'banana'" in msg and "get_object needs an object" in msg
    assert "chipstar_red (chipstar)" in msg  # what is known


def test_unknown_object_in_japanese_is_named_without_particles(vocab):
    with pytest.raises(UnresolvedRequest) as err:
        resolve("SmartPalV，私にバナナを持ってきて", vocab)
    assert err.value.part == "object"
    assert "'バナナ'" in str(err.value)


def test_equally_matched_objects_are_ambiguous():
    world = [dict(r) for r in WORLD]
    for r in world:
        if r["id"] == 7002:
            r["note"] += ";chipstar"  # now 'chipstar' names two objects equally well
    vocab = Vocabulary(world)
    with pytest.raises(UnresolvedRequest) as err:
        resolve("KXP, bring me the chipstar", vocab)
    assert err.value.part == "object"
    assert sorted(err.value.candidates) == ["chipstar_orange (object 7002)",
                                            "chipstar_red (object 7001)"]
    assert "chipstar_red" in str(err.value) and "chipstar_orange" in str(err.value)
    # a tag named in the text settles it
    assert resolve("KXP, bring me the orange chipstar", vocab).object_id == 7002


def test_a_tag_alone_must_pick_one_object(vocab):
    with pytest.raises(UnresolvedRequest) as err:
        resolve("KXP, bring me a snack", vocab)  # chipstar_red and chipstar_orange are snacks
    assert err.value.part == "object" and len(err.value.candidates) == 2
    assert resolve("KXP, bring me a drink", vocab).object_id == 7004


def test_two_robots_named(vocab):
    with pytest.raises(UnresolvedRequest) as err:
        resolve("KXP or SmartPalV, bring me the chipstar", vocab)
    assert err.value.part == "robot"
    assert "more than one robot" in str(err.value)


def test_no_robot_means_robot_0_when_allowed(vocab):
    req = resolve("bring me the chipstar", vocab)
    assert ids(req) == (8001, 0, 7001, 1001, 0)
    assert "robot 0 (the system chooses)" in req.explain()


def test_no_robot_is_an_error_when_not_allowed(vocab):
    with pytest.raises(UnresolvedRequest) as err:
        resolve("bring me the chipstar", vocab, allow_no_robot=False)
    assert err.value.part == "robot"
    msg = str(err.value)
    assert "no robot named in 'bring me the chipstar'" in msg
    assert "known robots: smartpal5_1 (SmartPalV), kxp (KXP)" in msg
    assert "robot_id 0" in msg


def test_no_task_lists_the_known_tasks(vocab):
    with pytest.raises(UnresolvedRequest) as err:
        resolve("KXP, juggle the chipstar", vocab)
    assert err.value.part == "task"
    assert "'juggle'" in str(err.value) and "get_object (bring)" in str(err.value)


def test_task_missing_what_it_needs(vocab):
    with pytest.raises(UnresolvedRequest) as err:
        resolve("KXP, patrol", vocab)  # patrol: 9001$rid 9006$oid 9007$oid | +
    assert err.value.part == "object"
    assert "patrol needs an object" in str(err.value)


def test_empty_text(vocab):
    with pytest.raises(UnresolvedRequest) as err:
        resolve(" 、。!? ", vocab)
    assert err.value.part == "text"


def test_nfkc_normalisation():
    assert normalise("ＳｍａｒｔＰａｌＶ，　私に！") == "smartpalv 私に"
    assert normalise("chipstar_red") == normalise("Chipstar Red") == "chipstar red"
    assert normalise("ｽﾏｰﾄﾊﾟﾙ") == "スマートパル"  # half-width katakana


@pytest.mark.parametrize("rpn, needs", [
    ("9001$oid 9002$oid + 9003$uid +", {"oid", "uid"}),
    ("9001$rid 9006$oid 9007$oid | +", {"rid", "oid"}),
    ("9001$-1$5.5$2.0$-1.5708 9001$-1$2.0$3.0$1.5708 +", set()),
    ("9001$pid +", {"pid"}),
])
def test_task_placeholders(rpn, needs):
    assert task_placeholders(rpn) == needs


def test_place_placeholder_must_be_named():
    vocab = Vocabulary(WORLD + [{"id": 8010, "type": "task", "name": "put_object",
                                 "etcdata": "9001$pid 9004$oid +", "note": "put"}])
    with pytest.raises(UnresolvedRequest) as err:
        resolve("KXP, put the chipstar", vocab)
    assert err.value.part == "place"
    req = resolve("KXP, put the chipstar on the small table", vocab)
    assert (req.object_id, req.place_id) == (7001, 6003)


def test_vocabulary_from_tmsdb_messages():
    fields = ("id", "type", "name", "note", "tag", "etcdata")
    msgs = [SimpleNamespace(**{k: r.get(k, "") for k in fields}) for r in WORLD]
    vocab = Vocabulary.from_tmsdb(msgs)
    assert ids(resolve("SmartPalV, bring me the chipstar", vocab)) == PAPER
    assert vocab.entities[7001].tags == ("snack", "red")
    assert vocab.entities[6010].rpn == ""  # furniture etcdata holds poses, not an RPN


def test_vocabulary_lookup(vocab):
    assert vocab.lookup("ＳｍａｒｔＰａｌＶ", "robot").id == 2002
    assert vocab.lookup("chipstar_red").id == 7001
    with pytest.raises(UnresolvedRequest, match="no robot named 'R2D2'.*smartpal5_1"):
        vocab.lookup("R2D2", "robot")


@pytest.mark.parametrize("record, field", [
    ({"type": "robot", "name": "x"}, "'id'"),
    ({"id": 1, "name": "x"}, "'type'"),
    ({"id": 1, "type": "robot", "name": ""}, "'name'"),
    ({"id": "two", "type": "robot", "name": "x"}, "'two'"),
])
def test_bad_records_name_the_field(record, field):
    with pytest.raises(ValueError, match=field):
        entity_from_record(record)


def test_every_robot_object_pair_in_both_languages(vocab):
    robots = {"SmartPalV": 2002, "KXP": 2006}
    objects = {"チップスター": 7001, "チップスターオレンジ": 7002, "お茶": 7004}
    for (robot, rid), (obj, oid) in itertools.product(robots.items(), objects.items()):
        assert ids(resolve(f"{robot}，私に{obj}を持ってきて", vocab)) == (8001, rid, oid, 1001, 0)
