"""Start and stop one real PX4 SITL (SIH quadrotor, headless) for tests and tools; no PX4 code here.

The build is named by the environment variable ``PX4_SITL_BUILD`` (e.g. /work/px4/src/build/px4_sitl_nolockstep,
see docs/px4-sitl.md). Instance N (1..9) runs in a fresh working directory (parameters start from the
airframe's defaults), with ``PX4_PARAM_<NAME>=<value>`` overrides in its environment, and talks on the ports
every PX4 SITL instance uses: it sends the offboard API link from UDP 14580+N to 127.0.0.1:14540+N (MAVSDK
``udpin://0.0.0.0:14540+N``), SIH's ground truth from 19450+N to 127.0.0.1:19410+N (the camera side-car's
``udpin://127.0.0.1:19410+N``) and the GCS link from 18570+N to 14550. N is chosen so that none of its ports is
in use, under a lock file so that two test processes never pick the same N.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

BUILD_ENV = "PX4_SITL_BUILD"
READY_TEXT = "Ready for takeoff"
READY_TIMEOUT_S = 120.0  # measured 3-4 s on an idle machine, up to ~60 s with the 2 shared cores saturated
STOP_TIMEOUT_S = 5.0  # SIGTERM, then this long before SIGKILL
INSTANCES = range(1, 10)  # instance 0 is what a developer's own PX4/QGC setup uses; ≥ 10 share 14549
LOCK_DIR = Path("/tmp")


def instance_ports(n: int) -> dict[str, int]:
    """The UDP ports PX4 SITL instance ``n`` binds or sends to (px4-rc.mavlink)."""
    return {
        "offboard_remote": 14540 + n,  # MAVSDK listens here
        "offboard_local": 14580 + n,
        "payload_local": 14280 + n,
        "payload_remote": 14030 + n,
        "gimbal_local": 13030 + n,
        "gimbal_remote": 13280 + n,
        "gcs_local": 18570 + n,
        "sih_local": 19450 + n,
        "sih_remote": 19410 + n,  # the camera side-car listens here
    }


def port_free(port: int) -> bool:
    """Whether UDP ``port`` can be bound on all interfaces right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def find_build() -> tuple[Path | None, str]:
    """(the build directory, "") or (None, why there is none)."""
    text = os.environ.get(BUILD_ENV, "")
    if not text:
        return None, f"{BUILD_ENV} is not set (the directory of a px4_sitl build; see docs/px4-sitl.md)"
    build = Path(text)
    if not (build / "bin" / "px4").is_file() or not (build / "etc").is_dir():
        return None, f"{BUILD_ENV}={text}: no bin/px4 and etc/ there"
    return build, ""


@dataclass
class Px4Sitl:
    """A running PX4 SITL instance."""

    instance: int
    process: subprocess.Popen[bytes]
    workdir: Path
    log_path: Path
    ready_s: float  # from start to READY_TEXT in its log

    @property
    def sysid(self) -> int:
        """Its MAVLink system id (MAV_SYS_ID = N + 1)."""
        return self.instance + 1

    @property
    def mavsdk_url(self) -> str:
        """Where MAVSDK listens for its offboard link."""
        return f"udpin://0.0.0.0:{14540 + self.instance}"

    @property
    def sidecar_url(self) -> str:
        """Where the camera side-car listens for SIH's ground truth."""
        return f"udpin://127.0.0.1:{19410 + self.instance}"

    def log_text(self) -> str:
        """Its console output so far."""
        return self.log_path.read_text(errors="replace")


@contextlib.contextmanager
def claim_instance() -> Iterator[int]:
    """An instance number whose ports are free, held under a lock file until the block ends."""
    for n in INSTANCES:
        lock = open(LOCK_DIR / f"px4-sitl-instance-{n}.lock", "w")  # noqa: SIM115 (held for the block)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        if not all(port_free(p) for p in instance_ports(n).values()):
            lock.close()
            continue
        try:
            yield n
        finally:
            lock.close()
        return
    raise RuntimeError(f"no PX4 SITL instance in {INSTANCES.start}..{INSTANCES.stop - 1} has its ports free")


def start(build: Path, workdir: Path, instance: int, params: dict[str, float | int] | None = None,
          ready_timeout_s: float = READY_TIMEOUT_S) -> Px4Sitl:
    """Start PX4 SITL SIH (quadrotor, headless) as instance ``instance`` in ``workdir`` and wait for
    READY_TEXT; RuntimeError with the log's tail if it exits or is not ready in time (it is then stopped)."""
    workdir.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_PARAM_")}
    env.update(PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim", HEADLESS="1")
    for name, value in (params or {}).items():
        env[f"PX4_PARAM_{name}"] = str(value)
    log_path = workdir / "px4.log"
    out: IO[bytes] = open(log_path, "wb")  # noqa: SIM115 (the child writes it; closed below)
    t0 = time.monotonic()
    try:
        proc = subprocess.Popen([str(build / "bin" / "px4"), "-i", str(instance), "-d", str(build / "etc")],
                                cwd=workdir, env=env, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    finally:
        out.close()
    sitl = Px4Sitl(instance, proc, workdir, log_path, 0.0)
    deadline = t0 + ready_timeout_s
    while True:
        text = sitl.log_text()
        if READY_TEXT in text:
            sitl.ready_s = time.monotonic() - t0
            return sitl
        if proc.poll() is not None or time.monotonic() > deadline:
            stop(sitl)
            why = f"exited with {proc.returncode}" if proc.returncode is not None else \
                f"not ready within {ready_timeout_s:.0f} s"
            tail = "\n".join(text.splitlines()[-25:])
            raise RuntimeError(f"PX4 SITL instance {instance} {why}; log tail:\n{tail}")
        time.sleep(0.1)


def stop(sitl: Px4Sitl) -> int | None:
    """SIGTERM to its process group, SIGKILL after STOP_TIMEOUT_S; its exit status."""
    proc = sitl.process
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(STOP_TIMEOUT_S)
    # Anything left in its group (a startup-script shell) goes too.
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode
