"""Ray for the tests, kept on loopback: a local Ray cluster binds the machine's interface address, so every
Ray process of the tests runs in a network namespace of its own with only `lo` (`unshare --net`, as root),
where Ray's node address is 127.0.0.1. Ray is never started outside such a namespace.

`python -m test.ray_helpers` brings `lo` up where neither `ip` nor `ifconfig` is installed."""

from __future__ import annotations

import fcntl
import os
import secrets
import shlex
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

from .conftest import REPO

RAY = Path(sys.executable).with_name("ray")
EPMF = [sys.executable, "-m", "epmf_ros.tools.cli"]
HEAD_PORT = 6379  # the namespace's own port space: no clash with another test run's cluster
# the module's cluster and its drivers share a token of their own (not ~/.ray/auth_token, which every Ray
# run of this user on the machine shares)
ENV = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}


def lo_up() -> None:
    """Set IFF_UP on `lo` (ioctl SIOCGIFFLAGS, SIOCSIFFLAGS on a struct ifreq of 40 bytes)."""
    get_flags, set_flags, up = 0x8913, 0x8914, 0x1
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        request = struct.pack("16sh22x", b"lo", 0)
        flags = struct.unpack("16sh22x", fcntl.ioctl(sock, get_flags, request))[1]
        fcntl.ioctl(sock, set_flags, struct.pack("16sh22x", b"lo", flags | up))


def lo_up_command() -> str:
    """A shell command that brings `lo` up in the current namespace."""
    if shutil.which("ip"):
        return "ip link set lo up"
    if shutil.which("ifconfig"):
        return "ifconfig lo up"
    return f"{shlex.quote(sys.executable)} -m test.ray_helpers"


def isolated(argv: list[str]) -> list[str]:
    """argv run in a new network namespace with only `lo`, up (the process keeps its pid: exec)."""
    return ["unshare", "--net", "sh", "-c", f'{lo_up_command()} && exec "$0" "$@"', *map(str, argv)]


def inside(netns_pid: int, argv: list[str]) -> list[str]:
    """argv run in the network namespace of process `netns_pid`."""
    return ["nsenter", f"--net=/proc/{netns_pid}/ns/net", *map(str, argv)]


def start_namespace() -> subprocess.Popen | None:
    """A process holding a namespace of its own with `lo` up; None where unshare is not permitted."""
    if not shutil.which("unshare") or not shutil.which("nsenter"):
        return None
    holder = subprocess.Popen(isolated(["sh", "-c", "echo up && exec sleep 3600"]), cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    if holder.stdout.readline().strip() != b"up":
        holder.wait()
        return None
    return holder


def start_head(netns_pid: int, temp_dir: Path) -> subprocess.Popen:
    """`ray start --head --block` in the namespace (two CPUs, a small object store, no dashboard)."""
    argv = [RAY, "start", "--head", "--block", "--port", HEAD_PORT, "--num-cpus", 2, "--include-dashboard",
            "false", "--object-store-memory", 100 << 20, "--temp-dir", temp_dir, "--disable-usage-stats"]
    head = subprocess.Popen(inside(netns_pid, argv), cwd=REPO, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    for line in head.stdout:
        if "Ray runtime started" in line:  # then keep its pipe drained, so that it never blocks on it
            threading.Thread(target=head.stdout.read, daemon=True).start()
            return head
    raise RuntimeError(f"ray start --head exited with {head.wait()}")


def stop(process: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL after 30 s."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def netns_of(pid: int) -> str | None:
    try:
        return os.readlink(f"/proc/{pid}/ns/net")
    except OSError:
        return None


def processes_in(netns: str, title: str = "") -> list[int]:
    """Pids in network namespace `netns` whose command line starts with `title`."""
    pids = [int(entry.name) for entry in Path("/proc").iterdir() if entry.name.isdigit()]
    return [pid for pid in pids if netns_of(pid) == netns and title_of(pid).startswith(title)]


def title_of(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def wait_for(netns: str, title: str, timeout: float = 120.0, running: subprocess.Popen | None = None) -> int:
    """The first pid of `title` in the namespace; fails after `timeout` or when `running` exits first."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pids := processes_in(netns, title):
            return pids[0]
        if running is not None and running.poll() is not None:
            raise AssertionError(f"the run ended before a {title} process appeared")
        time.sleep(0.02)
    raise AssertionError(f"no {title} process within {timeout} s")


if __name__ == "__main__":
    lo_up()
