"""The Grasp tab's plumbing without a browser or a server: the coalesced redraw loses no
request, and a typed pose is checked (the browser tests drive the whole tab)."""

import threading
import time

import numpy as np
import pytest

from app.tabs.grasp import GraspTab, _finite_vector


class _SlowReleaseLock:
    """A lock that dawdles before it releases: it widens the window between a drawing thread's
    last look at the pending flag and its release, where a request can be lost."""

    def __init__(self) -> None:
        self._lock = threading.Lock()

    def acquire(self, blocking: bool = True) -> bool:
        return self._lock.acquire(blocking)

    def release(self) -> None:
        time.sleep(0.002)
        self._lock.release()

    def locked(self) -> bool:
        return self._lock.locked()


def _bare_tab() -> GraspTab:
    """A GraspTab with only what ``update`` uses; ``_update_once`` records the pose it drew."""
    tab = GraspTab.__new__(GraspTab)
    tab._redraw_lock = _SlowReleaseLock()
    tab._pose_lock = threading.Lock()
    tab._pending = False
    tab.position = np.zeros(3)
    tab.drawn: list[float] = []

    def slow_draw() -> None:
        with tab._pose_lock:
            x = float(tab.position[0])
        time.sleep(0.002)  # long enough for requests to pile up behind it
        tab.drawn.append(x)

    tab._update_once = slow_draw
    return tab


def test_a_burst_of_redraw_requests_ends_with_the_latest_pose_drawn():
    tab = _bare_tab()

    def request(x: float) -> None:
        with tab._pose_lock:
            tab.position = np.array([x, 0.0, 0.0])
        tab.update()

    for burst in range(20):
        threads = [threading.Thread(target=request, args=(burst * 100 + i,)) for i in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        # Whatever thread drew last, the last drawing is of the pose recorded last.
        assert tab.drawn[-1] == float(tab.position[0])
        assert not tab._redraw_lock.locked()
    assert len(tab.drawn) < 20 * 8  # and requests did coalesce


@pytest.mark.parametrize("value", [(1.0, 2.0), (1.0, np.nan, 0.0), ("a", 1, 2), None])
def test_a_position_that_is_not_three_finite_numbers_is_a_value_error(value):
    with pytest.raises(ValueError, match="object position"):
        _finite_vector(value, 3, "object position (m)")


def test_three_finite_numbers_pass():
    np.testing.assert_array_equal(_finite_vector([0.5, 0, 0.1], 3, "p"), [0.5, 0.0, 0.1])


class _Input:
    def __init__(self, value) -> None:
        self.value = value


def test_typing_one_coordinate_keeps_the_others_exact():
    from app.readouts import rpy_deg, wxyz_from_rpy_deg
    from app.tabs.grasp import POSITION_DIGITS, RPY_DIGITS, _shown

    tab = GraspTab.__new__(GraspTab)
    tab._pose_lock = threading.Lock()
    tab.position = np.array([0.123456789, -0.2000004, 0.3])
    tab.wxyz = wxyz_from_rpy_deg(np.array([10.123456, -20.0, 30.0]))
    shown = _shown(tab.position, POSITION_DIGITS)
    tab.position_input = _Input((0.5, shown[1], shown[2]))            # the user typed x
    tab.rpy_input = _Input(_shown(rpy_deg(tab.wxyz), RPY_DIGITS))     # as the inputs show it
    position, wxyz = tab._typed_pose()
    np.testing.assert_array_equal(position, [0.5, -0.2000004, 0.3])   # y, z not rounded
    np.testing.assert_array_equal(wxyz, tab.wxyz)                     # nor the orientation
    tab.rpy_input = _Input((0.0, 0.0, 90.0))                          # the user typed a yaw
    _, wxyz = tab._typed_pose()
    np.testing.assert_allclose(wxyz, [np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)], atol=1e-12)
