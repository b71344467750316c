#!/usr/bin/python3
"""deploy/check-sanitizer-reports.py on hand-written report files: which
reports fail a sanitizer run and which are set aside.

  test_check_sanitizer_reports.py SOURCE_DIR
"""
import pathlib
import subprocess
import sys
import tempfile
import textwrap
import unittest

SOURCE = pathlib.Path(sys.argv.pop(1) if len(sys.argv) > 1 else ".").resolve()
SCRIPT = SOURCE / "deploy" / "check-sanitizer-reports.py"

INTERCEPTOR = "    #0 memcpy <null> (landmarc-locator+0x6a0b1) (BuildId: 1234)"
FAST_DDS = "    #{n} eprosima::fastdds::rtps::SharedMemSegment::get <null> (libfastrtps.so.2.9+0x4d2f1)"
GLIBC = "    #{n} __tz_convert <null> (libc.so.6+0xb3c21)"
OURS = ("    #{n} landmarc::LocatorService::publish() "
        "/src/services/locator/src/locator_service.cpp:512:7 (landmarc-locator+0x1a2b3)")
LIBSTDCXX_LOCK = "    #{n} std::mutex::lock() <null> (libstdc++.so.6+0xd1a2)"


def frames(*lines):
    return "\n".join(line.format(n=i) for i, line in enumerate(lines))


def race(first, second):
    """A TSan data race whose two accesses have the given stacks."""
    return textwrap.dedent("""\
        ==================
        WARNING: ThreadSanitizer: data race (pid=4242)
          Write of size 8 at 0x7b0400001234 by thread T3:
        {first}

          Previous read of size 8 at 0x7b0400001234 by thread T1:
        {second}

          Location is heap block of size 64 at 0x7b0400001200 allocated by thread T1:
        {ours}

          Thread T3 (tid=4250, running) created by main thread at:
        {ours}

        SUMMARY: ThreadSanitizer: data race
        ==================
        """).format(first=first, second=second, ours=frames(OURS))


def lock_inversion(first, second):
    return textwrap.dedent("""\
        ==================
        WARNING: ThreadSanitizer: lock-order-inversion (potential deadlock) (pid=4242)
          Cycle in lock order graph: M1 => M2 => M1

          Mutex M2 acquired here while holding mutex M1 in thread T2:
        {first}

          Mutex M1 previously acquired by the same thread here:
        {second}

          Mutex M2 (0x7b0c00000100) created at:
        {ours}

        SUMMARY: ThreadSanitizer: lock-order-inversion (potential deadlock)
        ==================
        """).format(first=first, second=second, ours=frames(OURS))


def unlock_of_unlocked(stack):
    return textwrap.dedent("""\
        ==================
        WARNING: ThreadSanitizer: unlock of an unlocked mutex (or by a wrong thread) (pid=4242)
        {stack}

          Location is global 'lock' of size 40 at 0x000001 (libfastrtps.so.2.9+0x1)

        SUMMARY: ThreadSanitizer: unlock of an unlocked mutex (or by a wrong thread)
        ==================
        """).format(stack=stack)


ASAN = textwrap.dedent("""\
    =================================================================
    ==4242==ERROR: AddressSanitizer: heap-use-after-free on address 0x602000000010
    READ of size 4 at 0x602000000010 thread T0
        #0 0x55 in landmarc::read_site /src/common/src/site.cpp:40:3
    SUMMARY: AddressSanitizer: heap-use-after-free /src/common/src/site.cpp:40:3
    """)
UBSAN = ("/src/common/src/windows.cpp:88:14: runtime error: 1e+308 is outside the range of "
         "representable values of type 'long'\n")


class CheckSanitizerReports(unittest.TestCase):
    def run_on(self, *files):
        """Exit status and output of the script on a folder of report files."""
        with tempfile.TemporaryDirectory() as folder:
            for i, text in enumerate(files):
                pathlib.Path(folder, f"report.landmarc-locator.{4242 + i}").write_text(text)
            done = subprocess.run([sys.executable, str(SCRIPT), folder], capture_output=True,
                                  text=True, timeout=60, check=False)
            return done.returncode, done.stdout + done.stderr

    def test_no_report_passes(self):
        rc, out = self.run_on()
        self.assertEqual(rc, 0, out)
        self.assertIn("in our code: none", out)

    def test_address_and_undefined_behaviour_reports_always_fail(self):
        for text in (ASAN, UBSAN):
            rc, out = self.run_on(text)
            self.assertEqual(rc, 1, out)
            self.assertIn("in our code: 1", out)

    def test_race_wholly_inside_fast_dds_is_set_aside(self):
        rc, out = self.run_on(race(frames(INTERCEPTOR, FAST_DDS), frames(FAST_DDS, OURS)))
        self.assertEqual(rc, 0, out)
        self.assertIn("set aside: 1 x WARNING: ThreadSanitizer: data race", out)

    def test_race_inside_glibc_is_set_aside(self):
        rc, out = self.run_on(race(frames(GLIBC, OURS), frames(GLIBC, FAST_DDS)))
        self.assertEqual(rc, 0, out)

    def test_race_with_one_access_in_our_code_fails(self):
        rc, out = self.run_on(race(frames(INTERCEPTOR, FAST_DDS), frames(INTERCEPTOR, OURS)))
        self.assertEqual(rc, 1, out)
        self.assertIn("locator_service.cpp:512", out)

    def test_lock_inversion_through_libstdcxx_into_our_code_fails(self):
        # std::mutex::lock is a wrapper: the frame that counts is the caller.
        ours = frames(INTERCEPTOR, LIBSTDCXX_LOCK, OURS)
        rc, out = self.run_on(lock_inversion(frames(FAST_DDS), ours))
        self.assertEqual(rc, 1, out)

    def test_lock_inversion_inside_fast_dds_is_set_aside(self):
        rc, out = self.run_on(lock_inversion(frames(INTERCEPTOR, FAST_DDS), frames(FAST_DDS)))
        self.assertEqual(rc, 0, out)
        # Fast DDS locking a std::mutex: the wrapper frame is passed over.
        via_libstdcxx = frames(INTERCEPTOR, LIBSTDCXX_LOCK, FAST_DDS)
        rc, out = self.run_on(lock_inversion(via_libstdcxx, via_libstdcxx))
        self.assertEqual(rc, 0, out)

    def test_unlock_report_blames_the_stack_under_its_warning(self):
        rc, out = self.run_on(unlock_of_unlocked(frames(INTERCEPTOR, FAST_DDS)))
        self.assertEqual(rc, 0, out)
        rc, out = self.run_on(unlock_of_unlocked(frames(INTERCEPTOR, OURS)))
        self.assertEqual(rc, 1, out)

    def test_one_bad_report_among_set_aside_ones_fails(self):
        aside = race(frames(FAST_DDS), frames(FAST_DDS))
        rc, out = self.run_on(aside, aside + race(frames(OURS), frames(FAST_DDS)))
        self.assertEqual(rc, 1, out)
        self.assertIn("set aside: 2 x", out)

    def test_unrecognised_sanitizer_output_fails(self):
        rc, out = self.run_on("==4242==WARNING: MemorySanitizer: use-of-uninitialized-value\n")
        self.assertEqual(rc, 1, out)


if __name__ == "__main__":
    unittest.main(verbosity=2)
