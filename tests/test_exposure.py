"""Exposure: ROS stays on loopback unless the user chooses an address; no input is ever evaluated.

* ``tms_bringup.network.configure`` (ROS-free) decides the address and the preload;
* a real bringup started from a shell with no ROS_IP / ROS_HOSTNAME: every socket that any of
  its processes (master, rosout, rosbag record, our nodes) listens on is a loopback one;
* the sources: no eval/exec, no unpickling, no unsafe YAML, no shell commands anywhere in src/.
"""
from __future__ import annotations

import ast
import os
import socket
import struct
import subprocess
from pathlib import Path

import pytest
from rosutil import WS, free_port, kill_strays, stop_process, wait_for

from tms_bringup import network

# --- configure ------------------------------------------------------------------------------


def test_no_address_set_means_loopback_and_the_preload():
    env = {"LD_LIBRARY_PATH": str(WS / "devel" / "lib")}
    message = network.configure(env)
    assert env["ROS_HOSTNAME"] == "127.0.0.1"
    assert env["LD_PRELOAD"].split(":")[0].endswith(network.LIBRARY)
    assert "loopback" in message


def test_an_address_chosen_by_the_user_is_kept_and_nothing_is_preloaded():
    env = {"ROS_IP": "10.1.2.3", "LD_LIBRARY_PATH": str(WS / "devel" / "lib")}
    message = network.configure(env)
    assert env["ROS_IP"] == "10.1.2.3" and "ROS_HOSTNAME" not in env
    assert "LD_PRELOAD" not in env
    assert "10.1.2.3" in message and "no authentication" in message


def test_a_remote_master_without_an_address_of_ours_is_refused():
    env = {"ROS_MASTER_URI": "http://10.0.0.5:11311"}
    with pytest.raises(network.NetworkError, match="ROS_IP"):
        network.configure(env)
    assert "ROS_HOSTNAME" not in env


def test_the_preload_is_added_once_before_what_was_there():
    env = {"LD_LIBRARY_PATH": str(WS / "devel" / "lib"), "LD_PRELOAD": "/x/libother.so"}
    network.configure(env)
    network.configure(env)
    parts = env["LD_PRELOAD"].split(":")
    assert parts[1:] == ["/x/libother.so"] and parts[0].endswith(network.LIBRARY)


# --- a real bringup -------------------------------------------------------------------------


def _listening() -> dict[int, str]:
    """inode -> "address:port" of every listening TCP socket (IPv4 and IPv6) of this host."""
    out = {}
    for name, family in (("tcp", socket.AF_INET), ("tcp6", socket.AF_INET6)):
        try:
            lines = Path(f"/proc/net/{name}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            local, state, inode = fields[1], fields[3], int(fields[9])
            if state != "0A":  # LISTEN
                continue
            addr_hex, port_hex = local.split(":")
            raw = bytes.fromhex(addr_hex)
            # /proc prints the address as 32-bit words in host order
            raw = b"".join(struct.pack("<I", struct.unpack(">I", raw[i:i + 4])[0])
                           for i in range(0, len(raw), 4))
            out[inode] = f"{socket.inet_ntop(family, raw)}:{int(port_hex, 16)}"
    return out


def _processes_of(master_uri: str) -> dict[int, str]:
    """pid -> program name of every process started against ``master_uri``."""
    needles = {f"ROS_MASTER_URI={master_uri}{tail}".encode() for tail in ("", "/")}
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needles & set((entry / "environ").read_bytes().split(b"\0")):
                argv = [a.decode(errors="replace")
                        for a in (entry / "cmdline").read_bytes().split(b"\0") if a]
                name = next((a.split(":=", 1)[1] for a in argv if a.startswith("__name:=")), "")
                if not name:  # the master, the bringup: the program, not its interpreter
                    progs = [Path(a).name for a in argv[:2] if not a.startswith("-")]
                    name = progs[-1] if progs else "?"
                found[int(entry.name)] = name
        except OSError:
            continue
    return found


def _sockets_of(pid: int) -> set[int]:
    inodes = set()
    try:
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(int(target[8:-1]))
    except OSError:
        pass
    return inodes


def test_a_bringup_from_a_plain_shell_listens_on_loopback_only(tmp_path):
    port = free_port()
    uri = f"http://127.0.0.1:{port}"
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_HOSTNAME", "ROS_IP")}
    env["ROS_MASTER_URI"] = uri  # no master there: the bringup starts one
    log = tmp_path / "bringup.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            ["rosrun", "tms_bringup", "bringup", "--db", str(tmp_path / "db.sqlite"),
             "--artifact-dir", str(tmp_path / "artifacts"), "--bag-dir", str(tmp_path / "bags")],
            env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        def ready() -> bool:
            if proc.poll() is not None:
                raise AssertionError(f"bringup exited {proc.returncode}:\n{log.read_text()}")
            return "tms_bringup: ready" in log.read_text(errors="replace")

        wait_for(ready, 60.0, interval=0.1, what="tms_bringup: ready")
        assert "ROS listens on loopback only" in log.read_text()
        listening = _listening()
        seen: dict[str, list[str]] = {}
        for pid, prog in _processes_of(uri).items():
            for inode in _sockets_of(pid):
                if inode in listening:
                    seen.setdefault(prog, []).append(listening[inode])
        names = " ".join(seen)
        # not vacuous: the master, roscpp's rosout and recorder, and our nodes were all found
        for expected in ("rosmaster", "rosout", "tms_recorder", "tms_ts_master",
                         "tms_db_manager"):
            assert expected in names, f"no listening socket found for {expected}: {seen}"
        exposed = {prog: [a for a in addrs if not a.startswith(("127.", "::1:"))]
                   for prog, addrs in seen.items()}
        exposed = {k: v for k, v in exposed.items() if v}
        assert not exposed, f"listening beyond loopback: {exposed}"
    finally:
        stop_process(proc, timeout=45)
        kill_strays(uri)


# --- the sources ----------------------------------------------------------------------------

_BANNED_CALLS = {"eval", "exec", "compile", "__import__", "input"}
_BANNED_ATTRS = {("pickle", "load"), ("pickle", "loads"), ("pickle", "Unpickler"),
                 ("marshal", "load"), ("marshal", "loads"), ("shelve", "open"),
                 ("yaml", "unsafe_load"), ("yaml", "full_load"), ("os", "system"),
                 ("os", "popen"), ("subprocess", "getoutput"), ("subprocess", "getstatusoutput")}
_SAFE_YAML_LOADERS = {"SafeLoader", "CSafeLoader", "BaseLoader", "CBaseLoader"}


def _sources() -> list[Path]:
    files = sorted((WS / "src").glob("*/src/**/*.py"))
    for script in sorted((WS / "src").glob("*/scripts/*")):
        if script.is_file() and script.read_bytes()[:2] == b"#!" and b"python" in \
                script.read_bytes().split(b"\n", 1)[0]:
            files.append(script)
    return files


def _safe_loader_names(tree: ast.AST) -> set[str]:
    """Names bound to a safe YAML loader in the module (``_LOADER = yaml.CSafeLoader``...)."""
    names = set(_SAFE_YAML_LOADERS)
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign):
            values = [node.value]
            if isinstance(node.value, ast.IfExp):
                values = [node.value.body, node.value.orelse]
            elif isinstance(node.value, ast.Call) and isinstance(node.value.func, ast.Name) \
                    and node.value.func.id == "getattr":
                values = list(node.value.args[1:])
            if all((isinstance(v, ast.Attribute) and v.attr in names) or
                   (isinstance(v, ast.Constant) and v.value in names) for v in values):
                names.update(t.id for t in node.targets if isinstance(t, ast.Name))
    return names


def _findings(path: Path, root: Path = WS) -> list[str]:
    tree = ast.parse(path.read_text(), str(path))
    safe_loaders = _safe_loader_names(tree)
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        where = f"{path.relative_to(root)}:{node.lineno}"
        if isinstance(f, ast.Name) and f.id in _BANNED_CALLS:
            found.append(f"{where}: {f.id}()")
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
            if (f.value.id, f.attr) in _BANNED_ATTRS:
                found.append(f"{where}: {f.value.id}.{f.attr}()")
            if f.value.id == "yaml" and f.attr in ("load", "load_all"):
                loader = next((k.value for k in node.keywords if k.arg == "Loader"),
                              node.args[1] if len(node.args) > 1 else None)
                name = getattr(loader, "attr", None) or getattr(loader, "id", None)
                if name not in safe_loaders:
                    found.append(f"{where}: yaml.{f.attr} without a safe loader")
        for k in node.keywords:
            if k.arg == "shell" and not (isinstance(k.value, ast.Constant) and
                                         k.value.value is False):
                found.append(f"{where}: a subprocess with shell=")
    return found


def test_no_source_evaluates_unpickles_or_shells_out():
    files = _sources()
    assert len(files) > 50, "the source scan found too few files to mean anything"
    findings = [f for path in files for f in _findings(path)]
    assert not findings, "\n".join(findings)


def test_the_scan_catches_what_it_bans(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import pickle, yaml, subprocess\n"
                   "eval(x)\npickle.loads(b)\nyaml.load(s, Loader=yaml.Loader)\n"
                   "subprocess.run(c, shell=True)\n"
                   "_L = yaml.CSafeLoader\nyaml.load(s, Loader=_L)\n")
    findings = [f.split(": ", 1)[1] for f in _findings(bad, tmp_path)]
    assert findings == ["eval()", "pickle.loads()", "yaml.load without a safe loader",
                        "a subprocess with shell="]

