"""Reading paced by what must be published (`wheelinsd.daemon.pacing`, `SerialSource.hold`):
the pacer never asks for bytes beyond the frame that makes the next pose, a held pty still
delivers every byte in order (the gathered frames in one chunk, a short count at its deadline),
and a pipeline on a pty records every byte, publishes on the grid and still says `stale`."""

from __future__ import annotations

import asyncio
import math
import os
import termios
import threading
import time
import tty

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wheelinsd.daemon.pacing import ReadPacer
from wheelinsd.daemon.pipeline import PoseSchedule
from wheelinsd.sources.serial import SerialSource

# -- the pacer alone: a stream model, no clock ------------------------------------------------


def frames(rate_hz: float, batch: int, n_frames: int, offset_s: float, jitter: list[float]):
    """Device times of each frame's samples (seconds), `batch` samples per frame."""
    period = 1.0 / rate_hz
    out = []
    for f in range(n_frames):
        first = offset_s + f * batch * period
        out.append([first + (k + jitter[(f * batch + k) % len(jitter)]) * period
                    for k in range(batch)])
    return out


def drive(stream, pose_hz, frame_bytes, extra_every=0, extra_bytes=0, lag_s=0.002):
    """Feed the pacer chunk by chunk as a VMIN port would deliver them on a real-time device
    (arrival = device time of the frame's last sample + lag), reading each chunk when the bytes
    asked for have arrived or at the deadline. Yields, per chunk, (hold asked before it, the
    bytes from then through the end of the frame holding the next pose-due sample, the
    arrival time of that frame, the chunk's frames, the read time)."""
    schedule = PoseSchedule(pose_hz)
    due = [any([schedule.due(t) for t in f]) for f in stream]  # every sample, in order
    sizes = [frame_bytes + (extra_bytes if extra_every and k % extra_every == 3 else 0)
             for k in range(len(stream))]
    arrival = [f[-1] + lag_s for f in stream]
    replay = PoseSchedule(pose_hz)
    pacer = ReadPacer()
    k, pending, last_t, hold = 0, 0, -math.inf, None
    while k < len(stream):
        nxt = next((j for j in range(k, len(stream)) if due[j]), None)
        through = None if nxt is None else sum(sizes[k : nxt + 1])
        if hold is None:
            end = k + 1
            read_at = arrival[k]
        else:
            until, need = hold
            end, got = k, 0
            while end < len(stream) and got < need and arrival[end] <= until:
                got += sizes[end]
                end += 1
            if got >= need:
                read_at = arrival[end - 1]
            elif end > k:
                read_at = until
            else:
                end, read_at = k + 1, arrival[k]
        chunk = stream[k:end]
        yield hold, through, None if nxt is None else arrival[nxt], list(range(k, end)), read_at
        samples = [t for f in chunk for t in f]
        posed = any([replay.due(t) for t in samples])  # all of them, in order
        last_t = samples[-1]
        hold = pacer.after(read_at, last_t, len(samples), sum(sizes[k:end]) + pending,
                           posed, replay.next_s(), 0)
        k = end


def test_steady_200_hz_stream_is_read_once_per_pose_with_the_pose_frame():
    """200 frames/s of one sample, poses at 50 Hz: after two poses, every chunk is the four
    frames through the next pose-due one, read when that frame arrives."""
    stream = frames(200.0, 1, 400, 0.0, [0.0])
    chunks = list(drive(stream, 50.0, 41))
    steady = chunks[10:-2]
    assert steady and all(len(frames_) == 4 for _, _, _, frames_, _ in steady)
    for hold, through, due_at, _frames, read_at in steady:
        assert hold[1] == through == 164  # exactly the bytes through the pose-due frame
        assert read_at == due_at  # the pose-due frame is read as it arrives
        assert hold[0] > due_at  # the deadline does not cut the wait short


def test_grid_between_samples_and_status_frames_still_read_the_pose_frame_at_once():
    """Samples 1.3 ms off the grid and a 30-byte status frame now and then: the frame holding
    the first sample at or after each grid point is never read later than it arrives."""
    stream = frames(200.0, 1, 600, 0.0013, [0.0])
    for hold, through, due_at, _frames, read_at in drive(stream, 50.0, 41, extra_every=37,
                                                         extra_bytes=30):
        if hold is not None and through is not None:
            assert hold[1] <= through
            assert read_at <= due_at


@settings(max_examples=60, deadline=None)
@given(rate=st.sampled_from([100.0, 200.0, 400.0, 1000.0]),
       pose_hz=st.sampled_from([1.0, 10.0, 25.0, 50.0, 100.0]),
       batch=st.integers(1, 4),
       offset=st.floats(0.0, 0.01),
       jitter=st.lists(st.floats(-0.02, 0.02), min_size=1, max_size=7),
       frame_bytes=st.integers(20, 120),
       extra_every=st.sampled_from([0, 5, 13]))
def test_the_pacer_never_asks_for_bytes_past_the_pose_frame(rate, pose_hz, batch, offset,
                                                            jitter, frame_bytes, extra_every):
    """Whatever the rates, frame sizes, batching, grid offset, timestamp jitter (2 % of a
    period) and extra frames: the count asked for never runs past the end of the frame that
    holds the next pose-due sample, so that frame is never kept waiting for bytes; every frame
    is read once, in order."""
    stream = frames(rate, batch, int(rate / batch * 0.6), offset, jitter)
    seen = []
    for hold, through, due_at, frames_, read_at in drive(stream, pose_hz, frame_bytes,
                                                         extra_every, 17):
        seen += frames_
        if hold is not None and through is not None:
            assert hold[1] <= through
            assert read_at <= due_at
    assert seen == list(range(len(stream)))


def test_no_hold_before_two_poses_nor_when_the_next_sample_is_due():
    pacer = ReadPacer()
    assert pacer.after(10.0, 0.0, 1, 41, True, 0.02, 0) is None  # one pose seen
    for k in range(1, 4):
        assert pacer.after(10.0 + k * 0.005, k * 0.005, 1, 41, False, 0.02, 0) is None
    assert pacer.after(10.02, 0.02, 1, 41, True, 0.04, 0) is not None
    poses_each_sample = ReadPacer()
    for k in range(10):
        t = k * 0.005
        assert poses_each_sample.after(10.0 + t, t, 1, 41, True, t + 0.005, 0) is None


# -- a real pty: what a hold does to the bytes --------------------------------------------------


class HeldPty:
    """A SerialSource on a pty whose test side writes frames once the source's VMIN is what
    the test expects (read with tcgetattr on the slave): no race with the loop, no timing."""

    def __init__(self, tmp_path):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.link = tmp_path / "ttyHELD0"
        self.link.symlink_to(os.ttyname(self.slave))

    def vmin(self) -> int:
        cc = termios.tcgetattr(self.slave)[6][termios.VMIN]
        return cc if isinstance(cc, int) else cc[0]

    def write_when(self, vmin: int, pieces: list[bytes]) -> threading.Thread:
        def run():
            while self.vmin() != vmin:
                time.sleep(0.001)
            for piece in pieces:
                os.write(self.master, piece)
                time.sleep(0.01)  # apart: each would be a chunk of its own without the hold
        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        return thread

    def close(self):
        os.close(self.master)
        os.close(self.slave)


def test_a_held_pty_gathers_the_frames_asked_for_into_one_chunk_then_reads_plainly(tmp_path):
    """Hold for 4 frames of 41 bytes (164, beyond the kernel's 64-byte read piece): one chunk
    of the four, in order; the hold lasts one wait, and one for more than VMIN can count
    (255) is not made, so the next frame comes alone."""
    pty = HeldPty(tmp_path)
    frames_ = [bytes([k]) * 41 for k in range(6)]

    async def main():
        source = SerialSource(str(pty.link))
        chunks = source.chunks()
        pty.write_when(0, [b"first"])
        got = [await asyncio.wait_for(anext(chunks), 10)]
        plain = pty.vmin()
        source.hold(time.monotonic() + 60.0, 164)
        writer = pty.write_when(164, frames_[:4])
        got.append(await asyncio.wait_for(anext(chunks), 10))
        writer.join()
        source.hold(time.monotonic() + 60.0, 300)  # beyond what VMIN can count: not made
        after = pty.write_when(plain, frames_[4:5])
        got.append(await asyncio.wait_for(anext(chunks), 10))
        after.join()
        await source.close()
        await chunks.aclose()
        return [data for _, data in got], source.holds_made

    data, holds = asyncio.run(main())
    pty.close()
    assert data == [b"first", b"".join(frames_[:4]), frames_[4]]
    assert holds == 1


def test_a_hold_whose_bytes_never_come_reads_what_waits_at_its_deadline(tmp_path):
    """A device that stops mid-hold: the bytes that did arrive are read at the deadline (then
    recorded and parsed), not left in the kernel."""
    pty = HeldPty(tmp_path)

    async def main():
        source = SerialSource(str(pty.link))
        chunks = source.chunks()
        pty.write_when(0, [b"x" * 41])
        await asyncio.wait_for(anext(chunks), 10)
        source.hold(time.monotonic() + 0.3, 200)
        pty.write_when(200, [b"y" * 41])
        item = await asyncio.wait_for(anext(chunks), 10)
        await source.close()
        await chunks.aclose()
        return item[1]

    data = asyncio.run(main())
    pty.close()
    assert data == b"y" * 41


def test_the_sim_source_at_real_time_gathers_what_a_hold_asks_for_every_byte_in_order():
    """`sim://` at speed 1 stands in for a port: a hold for four frames' bytes hands the four
    over in one chunk; the bytes are the simulator's, in order; at any other speed no holds."""
    from wheelinsd.sim import simulate
    from wheelinsd.sources.sim import SimSource

    want = b"".join(d for _, d in simulate("loops", seed=0, duration=0.4).chunks(batch=1))

    async def main():
        source = SimSource("loops", duration=0.4)
        sizes = []
        async for _, data in source.chunks():
            sizes.append(data)
            source.hold(time.monotonic() + 60.0, 164)
        return sizes

    got = asyncio.run(main())
    assert b"".join(got) == want
    assert all(len(chunk) >= 164 for chunk in got[1:-1])  # the first came unasked, the last
    assert not SimSource("loops", speed=4.0).holds and SimSource("loops").holds  # ran short


# -- the pipeline on a pty: paced reads, every byte recorded, a stall still said --------------


@pytest.mark.parametrize("paced", [True, False])
def test_a_paced_pipeline_records_every_byte_in_order_and_a_stall_is_still_stale(tmp_path,
                                                                                  paced):
    """Frames written into a pty at their real pace, then none: the daemon's reads were held
    (chunks of several frames; with `source.paced_reads = false` never), the capture holds
    exactly the bytes written, in order, every sample was stepped and every pose-due one
    published, and the stop of the stream is said `stale` after the timeout."""
    from wheelinsd.daemon.config import DaemonConfig
    from wheelinsd.daemon.pipeline import Pipeline
    from wheelinsd.ingest import Ingest
    from wheelinsd.io.capture_files import open_capture
    from wheelinsd.sim import simulate

    frames_ = list(simulate("loops", seed=0, duration=1.5).chunks(batch=1))
    master, slave = os.openpty()
    tty.setraw(slave)
    config = DaemonConfig().with_overrides({
        "source.uri": f"serial://{os.ttyname(slave)}?baud=921600", "source.paced_reads": paced,
        "publish.address": "udp://127.0.0.1:0", "publish.stale_timeout_s": 0.3,
        "record.dir": str(tmp_path / "caps")})
    pipeline = Pipeline(config)
    drained = threading.Event()

    def drain():  # what the daemon writes (its greeting) is read and dropped
        while not drained.is_set():
            try:
                os.read(master, 4096)
            except OSError:
                return

    def play():
        while pipeline.source.state != "connected":
            time.sleep(0.01)
        start, first = time.monotonic_ns(), frames_[0][0]
        for host_ns, data in frames_:
            delay = (start + host_ns - first - time.monotonic_ns()) / 1e9
            if delay > 0:
                time.sleep(delay)
            os.write(master, data)

    async def main():
        threading.Thread(target=drain, daemon=True).start()
        player = threading.Thread(target=play, daemon=True)
        player.start()
        run = asyncio.create_task(pipeline.run())
        while player.is_alive() or not pipeline.stale:
            assert not run.done(), "the daemon ended early"
            await asyncio.sleep(0.02)
        pipeline.stop()
        return await asyncio.wait_for(run, 30)

    status = asyncio.run(main())
    drained.set()
    os.close(master)
    os.close(slave)
    assert status == 0 and pipeline.stale
    written = b"".join(d for _, d in frames_)
    (capture,) = sorted((tmp_path / "caps").glob("*.wcap"))
    with open_capture(capture) as reader:
        records = [data for _, data in reader]
    assert b"".join(records) == written
    if paced:
        assert pipeline.source.holds_made > 0 and len(records) < 0.9 * len(frames_)  # gathered
    else:
        assert pipeline.source.holds_made == 0
    offline = Ingest().feed(written)  # every sample stepped, and each pose-due one published
    schedule = PoseSchedule(config.publish.rate_hz)
    due = sum(schedule.due(t) for t in offline[:, 0].tolist())
    assert pipeline.samples == len(offline) and pipeline.pose_seq >= due > 70


def test_what_the_consumer_raises_in_deliver_comes_out_of_chunks(tmp_path):
    pty = HeldPty(tmp_path)

    def deliver(host_ns, data):
        raise RuntimeError(f"bad chunk {data!r}")

    async def main():
        source = SerialSource(str(pty.link))
        source.deliver = deliver
        pty.write_when(0, [b"abc"])
        async for _ in source.chunks():
            raise AssertionError("delivered chunks are not yielded")

    try:
        asyncio.run(asyncio.wait_for(main(), 10))
    except RuntimeError as exc:
        assert str(exc) == "bad chunk b'abc'"
    else:
        raise AssertionError("nothing raised")
    pty.close()
