"""The one vehicle-restart detector (firmware_iface.link.RestartDetector), both policies."""

from __future__ import annotations

from firmware_iface import RestartDetector
from firmware_iface.link import RESTART_BEHIND_US, RESTART_CONFIRM

NEWEST = 600_000_000            # 10 min into the vehicle's life


def feed(det: RestartDetector, stamps, after_silence=False, now_s=0.0, dt_s=0.01) -> list[bool]:
    out = []
    for k, s in enumerate(stamps):
        assert det.behind(s, NEWEST, after_silence)
        out.append(det.offer(s, NEWEST, after_silence, now_s + k * dt_s))
    return out


def test_a_run_of_increasing_stamps_from_a_new_boot_confirms_a_restart_once():
    det = RestartDetector()
    got = feed(det, [100_000 + 20_000 * k for k in range(RESTART_CONFIRM)])
    assert got == [False] * (RESTART_CONFIRM - 1) + [True]
    assert det.run == []                       # cleared once confirmed


def test_one_stray_old_stamp_is_not_a_restart_and_a_newer_message_breaks_the_run():
    det = RestartDetector()
    assert not det.behind(NEWEST - RESTART_BEHIND_US // 2, NEWEST, after_silence=False)
    assert feed(det, [200_000, 220_000]) == [False, False]
    det.clear()                                 # the caller: a stamp that is not behind came
    assert feed(det, [240_000]) == [False]


def test_repeats_count_once_on_a_link_but_break_the_run_of_poses():
    link, poses = RestartDetector(), RestartDetector(repeats_break=True)
    stamps = [100_000, 120_000, 120_000, 140_000]
    assert feed(link, stamps) == [False, False, False, True]   # ATTITUDE + LOCAL_POSITION_NED of one instant
    assert feed(poses, stamps) == [False] * 4   # a replayed pose starts the run again
    assert poses.run == [120_000, 140_000]


def test_after_a_silence_the_run_must_keep_coming():
    det = RestartDetector(span_after_silence_s=0.03)
    late = [NEWEST - 500_000 + 1000 * k for k in range(RESTART_CONFIRM)]   # behind by any amount
    assert not any(feed(det, late, after_silence=True, dt_s=0.0))          # a backlog handed over at once
    det.clear()
    assert feed(det, late, after_silence=True, dt_s=0.02)[-1] is True      # a stream that kept coming
