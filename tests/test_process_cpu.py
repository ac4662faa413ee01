"""jobs/process_cpu.py: /proc's stat lines parsed, process trees, and CPU per wall second by group,
against the kernel's own accounting of this process (os.times) and of a child that spins."""

import os
import subprocess
import sys
import time

import pytest

from drake_baxter.jobs.process_cpu import CpuSampler, descendants, read_proc_stat

TICKS = os.sysconf("SC_CLK_TCK")


def test_a_stat_line_gives_the_parent_and_user_plus_system_time_even_with_odd_names():
    """The fields are counted from the name's last parenthesis: a name with spaces and ')' still parses."""
    rest = "S 41 42 42 0 -1 4194560 100 0 0 0 250 50 0 0 20 0 3 0 1000 1000 100"
    assert read_proc_stat(f"99 (python3) {rest}") == (41, 300 / TICKS)
    assert read_proc_stat(f"99 (a b) c)) {rest}") == (41, 300 / TICKS)
    with pytest.raises(ValueError):
        read_proc_stat("garbage without a name")


def test_this_process_reads_as_the_kernel_accounts_it():
    """/proc/self/stat's user + system time matches os.times() to a clock tick or two."""
    while time.process_time() < 0.05:  # some CPU to read
        pass
    parent, cpu = read_proc_stat(open(f"/proc/{os.getpid()}/stat").read())
    times = os.times()
    assert parent == os.getppid()
    assert cpu == pytest.approx(times.user + times.system, abs=3.0 / TICKS)


def test_descendants_are_the_whole_tree_below_a_root():
    parents = {1: 0, 2: 1, 3: 2, 4: 2, 5: 1, 6: 0, 7: 6}
    assert descendants(2, parents) == {2, 3, 4}
    assert descendants(1, parents) == {1, 2, 3, 4, 5}
    assert descendants(99, parents) == {99}


def test_a_spinning_child_counts_in_its_group_and_not_in_the_enclosing_one():
    """A child that spins for a known CPU time is in the group named before the enclosing one; the window
    is first to last sample; the groups' sum is at most the cores' time; ValueError on a single sample."""
    spin = "import time\nend = time.process_time() + 0.6\nwhile time.process_time() < end: pass\n"
    # It says when its interpreter is up, so that its start (tens of ms of CPU on a busy machine: a CI
    # run counted 0.63 s without this) is before the window.
    child = subprocess.Popen([sys.executable, "-c", f"import sys; print(flush=True); sys.stdin.read(); exec({spin!r})"],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE)  # fmt: skip
    try:
        child.stdout.readline()
        sampler = CpuSampler({"child": child.pid, "here": os.getpid()})
        sampler.sample()
        with pytest.raises(ValueError):
            sampler.per_wall_s()
        t0 = time.time()
        child.stdin.close()  # now it spins 0.6 s of CPU and exits
        while child.poll() is None:
            sampler.sample()
            time.sleep(0.05)
        sampler.sample()
        span = time.time() - t0
    finally:
        child.kill()
        child.wait()
        child.stdout.close()
    used = sampler.per_wall_s()
    # It ends within a sampling period (50 ms) of its last reading: 0.6 s of CPU, less up to that.
    assert 0.45 <= used["child"] * span <= 0.62
    assert used["here"] < used["child"]  # this process mostly slept
    assert used["child"] + used["here"] <= os.cpu_count() + 0.1
    with pytest.raises(ValueError):
        sampler.per_wall_s(until_epoch_s=t0 - 100.0)  # no sample that early
