"""Bad bags given to ``replay`` and ``report``: each says what is wrong, in one line, exit 2.

The bags are cut from a real ROS 1 bag of a TMS run (tests/bagfixture.py, written with Debian's
rosbag API, 2 KB chunks so that it has seven): empty, cut inside the first line, inside the file
header, inside a chunk, just before and inside the index, a garbled header, a bad magic line, what
a killed ``rosbag record`` leaves (``.bag.active``: no index, an open chunk), a foreign bag
(/chatter only, written with rosbags' writer), a text file, a PNG, a directory, a missing path.
The core functions raise their documented errors (bagdata.BagError, replay.ReplayError) naming
the file and the problem; the CLIs print one line per bad bag and exit 2; ``--repair`` recovers
every complete message of a damaged bag into a bag that rosbag, ``rosbag info`` and rosbags read.
Then random truncations and byte damage (hypothesis): every reader accepts or rejects, never
raises anything else, never hangs.
"""
from __future__ import annotations

import contextlib
import signal
import struct
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import figures
import pytest
from bagfixture import png_bytes, write_run_bag
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tms_bringup import replay, report
from tms_bringup.bagdata import BagError, read_bag, repaired_name, salvage

pytestmark = pytest.mark.fuzz

SCRIPTS = Path(__file__).resolve().parents[1] / "src" / "tms_bringup" / "scripts"
OP_CHUNK = 5


# ---------------------------------------------------------------- the good bag and its layout


def _records(data: bytes, pos: int = 13) -> list[tuple[int, dict[bytes, bytes], int, int]]:
    """(offset, header fields, data offset, data length) of each top-level record (the test's
    own reading of the format, independent of bagdata's)."""
    out = []
    while pos < len(data):
        (hlen,) = struct.unpack_from("<I", data, pos)
        fields, p = {}, pos + 4
        while p < pos + 4 + hlen:
            (flen,) = struct.unpack_from("<I", data, p)
            name, value = data[p + 4:p + 4 + flen].split(b"=", 1)
            fields[name] = value
            p += 4 + flen
        (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
        out.append((pos, fields, pos + 8 + hlen, dlen))
        pos += 8 + hlen + dlen
    return out


class Good:
    """The intact bag: its bytes, messages and where its chunks and index are."""

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag1 import Reader

        self.path = path
        self.data = path.read_bytes()
        self.records = _records(self.data)
        header = self.records[0][1]
        self.index_pos = struct.unpack("<Q", header[b"index_pos"])[0]
        self.chunks = [(pos, dpos + dlen) for pos, f, dpos, dlen in self.records
                       if f[b"op"] == bytes([OP_CHUNK])]
        with Reader(path) as reader:  # chunk_infos are in file order, as self.chunks
            self.messages = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
            self.per_chunk = [sum(n for n in info.connection_counts.values())
                              for info in reader.chunk_infos]

    def complete_before(self, cut: int) -> int:
        """Message records that end before byte ``cut`` (of complete chunks, and of the chunk
        the cut falls in: it is not compressed)."""
        n = 0
        for (pos, end), count in zip(self.chunks, self.per_chunk, strict=True):
            if end <= cut:
                n += count
            elif pos < cut:
                _, _, dpos, _ = next(r for r in self.records if r[0] == pos)
                p = dpos
                while p + 8 <= cut:
                    (hlen,) = struct.unpack_from("<I", self.data, p)
                    (dlen,) = struct.unpack_from("<I", self.data, p + 4 + hlen)
                    if p + 8 + hlen + dlen > cut:
                        break
                    n += b"op=\x02" in self.data[p + 4:p + 4 + hlen]
                    p += 8 + hlen + dlen
        return n


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Good:
    path = tmp_path_factory.mktemp("good") / "run.bag"
    write_run_bag(path, with_sim=False, chunk_threshold=2048)
    g = Good(path)
    assert len(g.chunks) >= 5 and len(g.messages) > 30
    return g


def _active(good: Good) -> bytes:
    """What a SIGKILLed ``rosbag record`` leaves: the header's index_pos, conn_count and
    chunk_count still 0, closed chunks, then an open chunk whose header says size 0 and whose
    records follow it (here: the good bag's last chunk's records), no index."""
    last_pos, _ = good.chunks[-1]
    data = bytearray(good.data[:last_pos])
    for name, width in ((b"index_pos=", 8), (b"conn_count=", 4), (b"chunk_count=", 4)):
        at = data.index(name, 0, 4117) + len(name)
        data[at:at + width] = bytes(width)
    fields = {b"compression": b"none", b"op": bytes([OP_CHUNK]), b"size": bytes(4)}
    header = b"".join(struct.pack("<I", len(k) + 1 + len(v)) + k + b"=" + v
                      for k, v in fields.items())
    _, _, dpos, dlen = next(r for r in good.records if r[0] == last_pos)
    return (bytes(data) + struct.pack("<I", len(header)) + header + struct.pack("<I", 0)
            + good.data[dpos:dpos + dlen])


def _foreign(path: Path) -> None:
    """A valid bag with none of our topics: std_msgs/String on /chatter (rosbags' writer)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    String = store.types["std_msgs/msg/String"]
    with Writer(path) as writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store,
                                     callerid="/talker")
        for i in range(5):
            writer.write(conn, (1_700_000_000 + i) * 10**9,
                         store.serialize_ros1(String(data=f"hello {i}"), "std_msgs/msg/String"))


# name -> (what report/read_bag says, what replay says, kind, messages --repair recovers:
#          None = not repairable, "all", or "cut" = every message record before the cut)
CASES = {
    "empty": ("empty file (0 bytes)", "empty file (0 bytes)", "empty", None),
    "cut_in_magic": ("truncated at byte 9, inside the bag's first line", None, "truncated", None),
    "cut_in_header": ("truncated at byte 200, inside the bag header", None, "truncated", None),
    "cut_mid_chunk": ("it ends inside chunk 3", None, "truncated", "cut"),
    "cut_before_index": ("just before its index", None, "truncated", "all"),
    "cut_in_index": ("inside its index", None, "truncated", "all"),
    "garbled_header": ("the bag header (byte 13) is damaged", None, "header", "all"),
    "bad_magic": ("bad magic: its first line is '#ROSBAG V9.9'", None, "version", None),
    "killed_recorder": ("not indexed: a recording that was not closed",
                        "the recording was not closed", "unindexed", "all"),
    "foreign": ("no ROS-TMS topics", "no ROS-TMS topics in this bag (it has /chatter)",
                "foreign", None),
    "text": ("not a ROS 1 bag (bad magic: a text file", None, "not_a_bag", None),
    "png": ("not a ROS 1 bag (bad magic: a PNG image", None, "not_a_bag", None),
    "directory": ("a directory, not a bag file", None, "directory", None),
    "missing": ("no such file", None, "missing", None),
}
DAMAGED = ("truncated", "header", "unindexed")  # replay says "not a readable ROS 1 bag: ..."


def _make(case: str, good: Good, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{case}.bag"
    data = good.data
    chunk3 = good.chunks[2]
    cuts = {"cut_in_magic": 9, "cut_in_header": 200, "cut_mid_chunk": (sum(chunk3)) // 2,
            "cut_before_index": good.index_pos, "cut_in_index": good.index_pos + 100}
    if case in cuts:
        path.write_bytes(data[:cuts[case]])
    elif case == "empty":
        path.write_bytes(b"")
    elif case == "garbled_header":
        path.write_bytes(data[:13] + b"\xff" * 8 + data[21:])
    elif case == "bad_magic":
        path.write_bytes(b"#ROSBAG V9.9\n" + data[13:])
    elif case == "killed_recorder":
        path = folder / f"{case}.bag.active"
        path.write_bytes(_active(good))
    elif case == "foreign":
        _foreign(path)
    elif case == "text":
        path.write_text("this is not a bag\nat all\n")
    elif case == "png":
        path.write_bytes(png_bytes(3))
    elif case == "directory":
        path.mkdir()
    elif case != "missing":
        raise AssertionError(case)
    return path


@pytest.fixture(scope="module")
def bad(good, tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("bad")
    return {case: _make(case, good, folder) for case in CASES}


def _expected(case: str, good: Good, cut: int) -> int:
    """The messages --repair recovers in ``case`` (a file of ``cut`` bytes)."""
    return len(good.messages) if CASES[case][3] == "all" else good.complete_before(cut)


# ---------------------------------------------------------------- the named cases


@pytest.mark.parametrize("case", list(CASES))
def test_read_bag_names_the_file_and_the_problem(case, bad, good):
    path = bad[case]
    says, _, kind, recover = CASES[case]
    with pytest.raises(BagError) as err:
        read_bag(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and says in text, text
    assert err.value.kind == kind and "\n" not in text
    if kind == "truncated":
        assert f"truncated at byte {path.stat().st_size}" in text
    assert err.value.repairable == (recover is not None), text
    if recover is not None:
        assert f"--repair recovers the {err.value.recoverable} messages" in text
        assert repaired_name(path).name in text
    if case == "foreign":
        assert "/chatter" in text


@pytest.mark.parametrize("case", list(CASES))
def test_replay_load_names_the_file_and_the_problem(case, bad):
    path = bad[case]
    says, replay_says, kind, _ = CASES[case]
    with pytest.raises(replay.ReplayError) as err:
        replay.load_recorded(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and (replay_says or says) in text, text
    if kind in DAMAGED and not replay_says:
        assert text.startswith(f"{path}: not a readable ROS 1 bag: "), text


@pytest.mark.parametrize("tool", ["report", "replay"])
def test_cli_prints_one_line_per_bad_bag_and_exits_2(tool, bad, capsys):
    main = report.main if tool == "report" else replay.main
    paths = [str(p) for p in bad.values()]
    assert main(paths) == 2
    out = capsys.readouterr()
    lines = out.err.splitlines()
    assert [line.split(": ", 2)[:2] for line in lines] == [[tool, p] for p in paths], out.err
    assert "Traceback" not in out.err and out.out == ""


@pytest.mark.parametrize("tool", ["report", "replay"])
def test_script_exits_2_with_one_line_per_bag_no_traceback(tool, bad, good, tmp_path):
    """The rosrun scripts themselves (a fresh interpreter, no master): exit 2, one line each."""
    paths = [str(bad["cut_mid_chunk"]), str(bad["png"]), str(bad["missing"])]
    proc = subprocess.run([sys.executable, str(SCRIPTS / tool), *paths], capture_output=True,
                          text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert [line.split(": ", 2)[:2] for line in lines] == [[tool, p] for p in paths], proc.stderr


@pytest.mark.parametrize("case", [c for c, v in CASES.items() if v[3] is not None])
def test_report_repair_recovers_what_the_bag_still_holds(case, bad, good, tmp_path):
    from rosbags.rosbag1 import Reader

    src = tmp_path / bad[case].name
    src.write_bytes(bad[case].read_bytes())
    out_dir = tmp_path / "report"
    assert report.main(["--repair", str(src), "--out", str(out_dir)]) == 0
    repaired = tmp_path / f"{case}.repaired.bag"
    assert (out_dir / "index.html").is_file()
    with Reader(repaired) as reader:
        got = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    assert len(got) == _expected(case, good, src.stat().st_size)
    assert len(got) > good.complete_before(good.chunks[2][0]) or CASES[case][3] == "all"
    assert not Counter(got) - Counter(good.messages), "messages not in the original bag"
    if CASES[case][3] == "all":
        assert sorted(got) == sorted(good.messages)
    # Debian's rosbag reads it too, with the same count
    import rosbag

    with rosbag.Bag(str(repaired)) as b:
        assert b.get_message_count() == len(got)
    assert src.read_bytes() == bad[case].read_bytes()  # the original is left as it was


def test_repaired_bag_passes_rosbag_info_and_replay_loads_it(bad, good, tmp_path):
    src = tmp_path / bad["cut_in_index"].name
    src.write_bytes(bad["cut_in_index"].read_bytes())
    run = replay.load_recorded(src, repair=True)
    assert run.path == tmp_path / "cut_in_index.repaired.bag" and run.note
    assert "recovered" in run.note and str(src) in run.note
    with pytest.raises(replay.ReplayError):
        replay.load_recorded(bad["png"], repair=True)  # nothing to repair in a PNG
    info = subprocess.run(["rosbag", "info", str(run.path)], capture_output=True, text=True,
                          timeout=60)
    assert info.returncode == 0, info.stderr
    assert f"messages:    {len(good.messages)}" in info.stdout, info.stdout


def test_salvage_of_a_killed_recorder_s_file_recovers_its_open_chunk(bad, good, tmp_path):
    out = tmp_path / "r.bag"
    rep = salvage(bad["killed_recorder"], out)
    assert rep.messages == len(good.messages) and rep.output == out and not rep.dropped
    assert read_bag(out).counts == read_bag(good.path).counts


# ---------------------------------------------------------------- random damage


class _Hang(Exception):
    pass


@contextlib.contextmanager
def _bound(seconds: float):
    """Interrupt the block after ``seconds`` (a hang), on the main thread's SIGALRM; the timer
    pytest-timeout may have set is put back afterwards, less the time spent here."""
    def on_alarm(signum, frame):
        raise _Hang()

    old = signal.signal(signal.SIGALRM, on_alarm)
    outer, interval = signal.setitimer(signal.ITIMER_REAL, seconds)
    start = time.monotonic()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        if outer:
            left = outer - (time.monotonic() - start)
            signal.setitimer(signal.ITIMER_REAL, max(left, 0.001), interval)


def _damage(data: bytes, how: str, a: int, b: int, junk: bytes) -> bytes:
    a, b = a % (len(data) + 1), b % (len(data) + 1)
    if how == "truncate":
        return data[:a]
    if how == "overwrite":
        return data[:a] + junk + data[a + len(junk):]
    if how == "cut_out":
        lo, hi = sorted((a, b))
        return data[:lo] + data[hi:]
    return data[:a] + junk + data[a:]  # insert


def test_random_damage_is_read_or_rejected_never_a_crash(good, tmp_path):
    stats = Counter()
    failures: list[str] = []
    target = tmp_path / "fuzz.bag"

    def call(what: str, fn) -> object:
        try:
            with _bound(10.0):
                return fn()
        except (BagError, replay.ReplayError):
            stats[f"{what}_rejected"] += 1
        except _Hang:
            stats["hangs"] += 1
            failures.append(f"{what} hung")
        except Exception as exc:  # noqa: BLE001 - what the test is looking for
            stats["crashes"] += 1
            failures.append(f"{what}: {type(exc).__name__}: {exc}")
        return None

    @settings(max_examples=figures.count(40, 400), deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture,
                                     HealthCheck.too_slow])
    @given(how=st.sampled_from(["truncate", "overwrite", "cut_out", "insert"]),
           a=st.integers(0, 1 << 20), b=st.integers(0, 1 << 20),
           junk=st.binary(min_size=1, max_size=64))
    def run(how, a, b, junk):
        stats["inputs"] += 1
        target.write_bytes(_damage(good.data, how, a, b, junk))
        before = len(failures)
        if call("read_bag", lambda: read_bag(target)) is not None:
            stats["valid"] += 1
        call("replay.load_recorded", lambda: replay.load_recorded(target))
        out = tmp_path / "fuzz.repaired.bag"
        out.unlink(missing_ok=True)
        done = call("salvage", lambda: salvage(target, out))
        if done is not None and out.exists():
            call("read_bag(salvaged)", lambda: read_bag(out))
        assert len(failures) == before, failures[before:]

    try:
        run()
    finally:
        figures.record("fuzz", "damaged bags (replay, report, --repair)",
                       inputs=stats["inputs"], valid=stats["valid"],
                       rejected=stats["read_bag_rejected"], crashes=stats["crashes"],
                       hangs=stats["hangs"])
    assert stats["crashes"] == stats["hangs"] == 0, failures[:5]
    assert stats["valid"] + stats["read_bag_rejected"] == stats["inputs"]
