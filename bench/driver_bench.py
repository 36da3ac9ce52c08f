"""Driver benchmarks: codec decode throughput and the CPU share of live acquisition.

    .venv/bin/python bench/driver_bench.py [--seconds 10]

1. Decode throughput on one core (frames/s, median of 5; bench/decode_bench.py's function)
   for each serial codec, and the CAN assembler's samples/s (4 messages a sample).
2. Live 1 kHz acquisition through a pty: the simulated device runs in a subprocess (so its
   CPU is not counted); this process runs the real SerialDriver (receive thread + read()
   loop) and its CPU time (time.process_time, all threads) is divided by wall time.
   Goals: >= 1,000,000 KVH frames/s decode; live 1 kHz acquisition <= 3 % of one core.
3. Live CAN at 1 kHz, what the daemon's acquisition runs: the driver's receive thread and a
   thread calling read() and writing the rows into a ring buffer (benchd/bench/acquire.py
   ``Acquisition.run``); the CPU of those threads only (each thread's CPU clock), never the
   simulated device's.  Two links: (a) the socketcan receive path (drivers/can_rx.py's
   raw-socket source on a python-can SocketcanBus) on a loopback UDP socket pair
   (drivers/sim/socketcan.py) with the device in a subprocess, as a real adapter would be;
   (b) python-can's virtual bus, where the device can only be a thread of this process
   (its CPU is printed apart; it shares the GIL and caches with the driver).  Also as CPU
   per sample, i.e. the share at a full 1 kHz even if the device falls behind on a loaded
   machine.  Medians of ``--repeats`` runs (3).  Goal <= 3 % of one core.
   ``--compare`` adds the per-message cantools assembler on the virtual bus.

    .venv/bin/python bench/driver_bench.py --can-only   # only part 3 (and the CAN decode rates)
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if __package__ in (None, ""):  # run as a script from the repo root or bench/
    sys.path.insert(0, str(ROOT))

from drivers.can_batch import BatchCanAssembler  # noqa: E402
from drivers.can_codec import CanAssembler, CanEncoder  # noqa: E402
from drivers.serial_driver import SerialDriver  # noqa: E402

GOAL_KVH = 1_000_000.0
GOAL_LIVE = 0.03


def decode_rates() -> dict[str, float]:
    try:
        sys.path.insert(0, str(ROOT / "bench"))
        from decode_bench import decode_throughput  # the codec helper's benchmark
    except ImportError:  # pragma: no cover - only if the other benchmark is missing
        return {}
    return {fmt: decode_throughput(fmt) for fmt in ("kvh1750", "fogq")}


def can_assembler_rate(cls: type[CanAssembler] = CanAssembler, n: int = 20000,
                       repeats: int = 5, block: int | None = None) -> float:
    """Samples/s of one assembler on one core, messages fed ``block`` at a time (None: all
    at once)."""
    rng = np.random.default_rng(0)
    msgs = CanEncoder().encode(np.arange(n), rng.normal(0, 1e-4, (n, 3)),
                               rng.normal(9.8e-3, 1e-5, (n, 3)))
    flat = [(aid, d, 0.0) for s in msgs for aid, d in s]
    step = block or len(flat)
    rates = []
    for _ in range(repeats):
        asm = cls()
        t0 = time.thread_time()
        k = sum(asm.feed(flat[i:i + step]).size for i in range(0, len(flat), step))
        rates.append(k / (time.thread_time() - t0))
    return statistics.median(rates)


def live_serial_share(
    fmt: str, rate_hz: float, seconds: float, baud: int = 921600
) -> tuple[float, dict]:
    """(CPU time / wall time of this process, driver counters) while reading a subprocess
    device at ``rate_hz`` in real time."""
    proc = subprocess.Popen(
        [sys.executable, __file__, "--device", fmt, "--rate", str(rate_hz), "--baud", str(baud)],
        cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdin is not None
        path = proc.stdout.readline().strip()
        if not path:
            raise RuntimeError("simulated device did not start")
        with SerialDriver(path, format=fmt, rate_hz=rate_hz, baud=baud) as drv:
            # warm up until data flows (the device waits for the reader, then settles)
            end = time.monotonic() + 10
            while time.monotonic() < end and drv.read(0.1).size == 0:
                pass
            n = 0
            c0, t0 = time.process_time(), time.monotonic()
            while time.monotonic() - t0 < seconds:
                n += drv.read(timeout=0.1).size
            share = (time.process_time() - c0) / (time.monotonic() - t0)
            counters = drv.counters.as_dict()
            counters["samples_read"] = n
    finally:
        if proc.stdin is not None:
            proc.stdin.close()
        proc.wait(timeout=10)
    return share, counters


def _thread_cpu(ident: int) -> float:
    """CPU seconds of one thread of this process (its CLOCK_THREAD_CPUTIME_ID, to the
    nanosecond; /proc's per-thread ticks are 10 ms)."""
    return time.clock_gettime(time.pthread_getcpuclockid(ident))


def _thread_sys(native_id: int) -> float:
    """Kernel CPU seconds of one thread (/proc ticks, 10 ms resolution)."""
    fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[12]) / os.sysconf("SC_CLK_TCK")


def _acquire(drv, seconds: float, others: list[threading.Thread] = ()) -> dict:
    """What the daemon's acquire thread does (benchd/bench/acquire.py ``Acquisition``):
    ``read()`` and the rows into a ring buffer, for ``seconds`` after data flows.  CPU of the
    driver's receive thread(s) and of this reading thread, each from its own CPU clock;
    ``others`` (an in-process device) are timed apart."""
    from drivers.ringbuffer import RingBuffer

    ring = RingBuffer(200_000)
    end = time.monotonic() + 10
    while drv.read(0.1).size == 0 and time.monotonic() < end:
        pass
    rx = [t.ident for t in drv._threads]
    me = threading.get_ident()
    ot = [t.ident for t in others]
    n = reads = 0
    lost0 = drv.counters.lost
    rx_native = [t.native_id for t in drv._threads]
    sys0 = sum(_thread_sys(t) for t in rx_native)
    c0 = {t: _thread_cpu(t) for t in rx + [me] + ot}
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        batch = drv.read(timeout=0.2)
        reads += 1
        for piece in batch.pieces():
            if isinstance(piece, np.ndarray):
                ring.write(piece)
                n += int(piece.size)
    wall = time.monotonic() - t0
    d = {t: _thread_cpu(t) - c for t, c in c0.items()}
    rx_sys = sum(_thread_sys(t) for t in rx_native) - sys0
    out = drv.counters.as_dict()
    out["lost"] -= lost0  # in the measured window
    rx_s, read_s = sum(d[t] for t in rx), d[me]
    out.update(share=(rx_s + read_s) / wall, rx_share=rx_s / wall, read_share=read_s / wall,
               rx_sys_share=rx_sys / wall,
               other_share=sum(d[t] for t in ot) / wall, samples_per_s=n / wall,
               reads_per_s=reads / wall, cpu_us_per_sample=1e6 * (rx_s + read_s) / max(n, 1))
    return out


def live_can_share(rate_hz: float, seconds: float, per_message: bool = False) -> dict:
    """Live CAN on python-can's virtual bus: the device is a thread of this process (the
    virtual bus exists in one process only); its CPU is reported apart, but it shares the
    GIL and the caches with the driver.  ``per_message``: the per-message cantools
    assembler the batch decoder replaced, for the before/after figure under the same load."""
    from drivers.sim.driver import open_sim

    drv = open_sim(transport="can", rate_hz=rate_hz, speed=1.0)
    try:
        if per_message:
            drv.assembler = CanAssembler(drv.assembler.layout)
        dev = [t for t in threading.enumerate() if t.name == "SimCanDevice"]
        return _acquire(drv, seconds, dev)
    finally:
        drv.close()


def live_socket_share(rate_hz: float, seconds: float) -> dict:
    """Live CAN through the socketcan receive path: the simulated device runs in a
    subprocess and writes kernel ``struct can_frame`` datagrams (python-can's SocketcanBus
    send) into a SOCK_SEQPACKET pair; the driver reads its end as a SocketcanBus
    (drivers/sim/socketcan.py) with drivers/can_rx.py's raw-socket source.  Only the socket
    family differs from a real can0 (no vcan module on this machine)."""
    from drivers.can_driver import CanDriver
    from drivers.sim.socketcan import SocketPairCanBus, socket_pair

    dev_end, rd_end = socket_pair()
    proc = subprocess.Popen(
        [sys.executable, __file__, "--can-device", str(dev_end.fileno()), "--rate", str(rate_hz)],
        cwd=ROOT, stdin=subprocess.PIPE, pass_fds=(dev_end.fileno(),),
    )
    dev_end.close()
    try:
        assert proc.stdin is not None
        with CanDriver(bus=SocketPairCanBus(rd_end), rate_hz=rate_hz) as drv:
            proc.stdin.write(b"go\n")  # the reader is up: the device may start
            proc.stdin.flush()
            return _acquire(drv, seconds)
    finally:
        if proc.stdin is not None:
            proc.stdin.close()
        proc.wait(timeout=10)


def run_can_device(fd: int, rate_hz: float) -> int:
    """Child process: a real-time simulated fogq CAN device sending on socket ``fd`` until
    stdin closes."""
    import socket

    from drivers.sim.can_device import SimCanDevice
    from drivers.sim.socketcan import SocketPairCanBus

    bus = SocketPairCanBus(socket.socket(fileno=fd), "device")
    with SimCanDevice(bus=bus, rate_hz=rate_hz, speed=1.0) as dev:
        sys.stdin.readline()  # the reader is up
        dev.start()
        sys.stdin.read()
    bus.shutdown()
    return 0


def run_device(fmt: str, rate_hz: float, baud: int) -> int:
    """Child process: a real-time simulated device; prints its pty path, runs until stdin
    closes."""
    from drivers.sim.serial_device import SimSerialDevice

    with SimSerialDevice(fmt, baud=baud, rate_hz=rate_hz, speed=1.0) as dev:
        print(dev.path, flush=True)
        dev.start()
        sys.stdin.read()
    return 0


def _can_line(name: str, runs: list[dict]) -> None:
    """Medians over the runs: the share of the driver's threads (receive + the reading
    thread) measured, and CPU per sample as the share at a full 1 kHz."""
    def med(key: str) -> float:
        return statistics.median(r[key] for r in runs)

    at_1k = med("cpu_us_per_sample") * 1000.0 / 1e6
    verdict = "met" if at_1k <= GOAL_LIVE else "NOT met"
    print(f"live can       1000 Hz {name}: {100 * med('share'):5.2f} % of one core measured "
          f"(driver threads), {med('samples_per_s'):.0f} samples/s delivered; "
          f"{med('cpu_us_per_sample'):.1f} us CPU per sample = {100 * at_1k:.2f} % of one core "
          f"at 1 kHz (goal <= 3 %: {verdict}); lost {sum(r['lost'] for r in runs)}, "
          f"median of {len(runs)} runs {[round(100 * r['share'], 2) for r in runs]}")
    other = (f"; the in-process device thread {100 * med('other_share'):.1f} % (not counted)"
             if med("other_share") else "")
    print(f"               of which receive thread {100 * med('rx_share'):.2f} % (in the kernel "
          f"{100 * med('rx_sys_share'):.2f} %), read() + ring "
          f"write {100 * med('read_share'):.2f} % ({med('reads_per_s'):.0f} reads/s){other}")


def can_figures(a: argparse.Namespace) -> int:
    print(f"decode can      {can_assembler_rate():14,.0f} samples/s on one core (4 msgs each), "
          "per-message cantools assembler")
    for block in (48, None):
        r = can_assembler_rate(BatchCanAssembler, block=block)
        how = f"{block} messages a call" if block else "one call"
        print(f"decode can      {r:14,.0f} samples/s on one core, batch decoder ({how})")
    # What is counted: the CPU time of the driver's receive thread and of the thread that
    # calls read() and writes the rows into a ring buffer (the daemon's acquire thread),
    # never the simulated device's.  CPU per sample x 1000 is the share at a full 1 kHz
    # (pessimistic when the device falls behind on a loaded machine).
    print("(CPU of the driver's receive thread + the reading thread that writes a ring buffer "
          "as the daemon does, each thread's CPU clock; the device's CPU is not counted)")
    cases = [("socketcan path, device in a subprocess",
              lambda: live_socket_share(1000.0, a.seconds)),
             ("virtual bus, device thread in-process",
              lambda: live_can_share(1000.0, a.seconds))]
    if a.compare:
        cases.append(("virtual bus, per-message cantools (before)",
                      lambda: live_can_share(1000.0, a.seconds, per_message=True)))
    for name, run in cases:
        _can_line(name, [run() for _ in range(a.repeats)])
    print(f"load average {', '.join(f'{x:.1f}' for x in os.getloadavg())} (2 cores, shared)")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0, help="live measurement duration")
    p.add_argument("--device", help=argparse.SUPPRESS)  # internal: run the child device
    p.add_argument("--rate", type=float, default=1000.0, help=argparse.SUPPRESS)
    p.add_argument("--baud", type=int, default=921600, help=argparse.SUPPRESS)
    p.add_argument("--can-device", type=int, help=argparse.SUPPRESS)  # internal: CAN child
    p.add_argument("--can-only", action="store_true", help="only the CAN figures")
    p.add_argument("--repeats", type=int, default=3, help="live CAN runs per case (median)")
    p.add_argument("--compare", action="store_true",
                   help="also the per-message cantools assembler (before) on the virtual bus")
    a = p.parse_args(argv)
    if a.device:
        return run_device(a.device, a.rate, a.baud)
    if a.can_device is not None:
        return run_can_device(a.can_device, a.rate)
    if a.can_only:
        return can_figures(a)
    rates = decode_rates()
    for fmt, r in rates.items():
        print(f"decode {fmt:8s} {r:14,.0f} frames/s on one core (median of 5)")
    if "kvh1750" in rates:
        ok = rates["kvh1750"] >= GOAL_KVH
        print(f"  kvh1750 goal >= {GOAL_KVH:,.0f} frames/s: {'met' if ok else 'NOT met'}")
    # fogq (48 bytes) at 2 kHz needs 960 kbaud: the bench's FOG link runs at 2 Mbaud
    for fmt, rate, baud in (("kvh1750", 1000.0, 921600), ("fogq", 2000.0, 2000000)):
        share, c = live_serial_share(fmt, rate, a.seconds, baud)
        verdict = "met" if share <= GOAL_LIVE else "NOT met"
        print(f"live {fmt:8s} {rate:5.0f} Hz, {baud} baud pty: {100 * share:5.2f} % of one core "
              f"(goal <= 3 %: {verdict}); {c['samples_read']} samples, lost {c['lost']}, "
              f"crc errors {c['crc_errors']}")
    can_figures(a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
