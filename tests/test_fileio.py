"""app.fileio: whole-file writes and the write queue that takes a run's writes off its stepping thread."""
import errno
import threading

import pytest

from app.fileio import WriteQueue, atomic_write_text


def test_the_write_queue_keeps_the_order_and_finishes_on_drain(tmp_path):
    q = WriteQueue(depth=2)
    done = []
    for i in range(20):
        q.put(lambda i=i: (atomic_write_text(tmp_path / f"f{i}.txt", str(i)), done.append(i)))
    q.drain()
    assert done == list(range(20))
    assert [(tmp_path / f"f{i}.txt").read_text() for i in range(20)] == [str(i) for i in range(20)]
    assert q.busy_s > 0.0
    q.close()


def test_a_failed_write_drops_the_later_ones_and_is_raised_in_the_callers_thread(tmp_path):
    q = WriteQueue()
    gate = threading.Event()
    done = []

    def fail():
        gate.wait(5)
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "frame_00001.png"))

    q.put(lambda: done.append("before"))
    q.put(fail)
    q.put(lambda: done.append("after"))  # handed in before the failure is known: dropped, not written
    gate.set()
    with pytest.raises(OSError, match="No space left"):
        q.drain()
    assert done == ["before"]
    with pytest.raises(OSError, match="No space left"):
        q.put(lambda: done.append("later"))
    q.close()
    assert done == ["before"]


def test_close_finishes_the_writes_handed_in(tmp_path):
    q = WriteQueue(depth=1)
    for i in range(5):
        q.put(lambda i=i: atomic_write_text(tmp_path / f"g{i}.txt", str(i)))
    q.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"g{i}.txt" for i in range(5)]
    with pytest.raises(RuntimeError, match="closed"):
        q.put(lambda: None)
