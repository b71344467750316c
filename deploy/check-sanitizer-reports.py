#!/usr/bin/python3
"""Sorts the sanitizer reports of a test run; exits 1 if any is ours.

  deploy/check-sanitizer-reports.py DIR

DIR holds the files that ASan, UBSan and TSan wrote through
log_path=DIR/report (deploy/test.sh --sanitize). Every AddressSanitizer,
LeakSanitizer and UBSan report counts. A ThreadSanitizer report is set aside
only when every access or lock in it (the first frame below the sanitizer's
own interceptor: memcpy, pthread_mutex_lock, ...) lies inside Fast DDS's
library or glibc: Debian's libfastrtps is not instrumented, so TSan sees its
shared-memory transport (written by one process, read by another) and its
internal lock order but not the synchronisation behind them; glibc guards
its own state (e.g. the time zone that tzset() and localtime() share) with
internal locks TSan does not see either. A report with
one access or lock in our code, or in any other library, fails the run.
"""
import pathlib
import re
import sys

FRAME = re.compile(r"^\s+#\d+ ")
# The module of a frame: "(libstdc++.so.6+0xd1a2)" -> "libstdc++.so.6".
MODULE = re.compile(r"\((\S+)\+0x[0-9a-f]+\)")
# Lines that open a stack TSan blames: an access or a lock acquisition.
BLAMED = re.compile(
    r"^\s+(Write|Read|Previous write|Previous read|Atomic|Previous atomic)"
    r"|^\s+Mutex M\d+ (acquired here|previously acquired)")
# Lines that open a stack that only describes (where a mutex, a thread or
# the memory came from).
DESCRIBED = re.compile(r"^\s+(Location is|Mutex M\d+ (\(.*\) )?created|Thread T\d+)")
UNINSTRUMENTED = ("(libfastrtps.so", "(libc.so.6")


def first_real_frame(frames):
    """The first frame that is not a sanitizer interceptor (no source, in the
    executable itself) nor a libstdc++ wrapper around one."""
    for frame in frames:
        module = MODULE.search(frame)
        if " <null> (" in frame and module and ".so" not in module.group(1):
            continue  # an interceptor, linked into the executable
        if "(libstdc++.so" in frame and ("mutex" in frame or "thread" in frame):
            continue
        return frame
    return frames[0] if frames else ""


def tsan_reports(text):
    """Each ThreadSanitizer report of a file, as its lines."""
    report = None
    for line in text.splitlines():
        if line.startswith("WARNING: ThreadSanitizer"):
            if report:
                yield report
            report = [line]
        elif line.startswith("SUMMARY: ThreadSanitizer"):
            if report:
                yield report
            report = None
        elif report is not None:
            report.append(line)
    if report:
        yield report


def blamed_stacks(report):
    """The stacks of a TSan report's accesses and lock acquisitions. A report
    with none of those headers (e.g. an unlock of an unlocked mutex) blames
    the stack right under its WARNING line."""
    stacks, current, mode = [], None, "blamed"
    for line in report[1:]:
        if BLAMED.match(line):
            current, mode = [], "blamed"
            stacks.append(current)
        elif DESCRIBED.match(line):
            current, mode = None, "described"
        elif FRAME.match(line):
            if current is None and mode == "blamed" and not stacks:
                current = []
                stacks.append(current)
            if current is not None:
                current.append(line)
        elif line.strip() == "":
            current = None
    return stacks


def main():
    folder = pathlib.Path(sys.argv[1])
    ours, fast_dds = [], {}
    for path in sorted(folder.glob("report.*")):
        text = path.read_text(errors="replace")
        if re.search(r"ERROR: (Address|Leak)Sanitizer|runtime error:|UndefinedBehaviorSanitizer",
                     text):
            ours.append((path, text.splitlines()))
            continue
        for report in tsan_reports(text):
            stacks = blamed_stacks(report)
            if stacks and all(any(lib in first_real_frame(s) for lib in UNINSTRUMENTED)
                              for s in stacks):
                kind = re.sub(r" \(pid=\d+\)", "", report[0])
                fast_dds[kind] = fast_dds.get(kind, 0) + 1
            else:
                ours.append((path, report))
        if text.strip() and "ThreadSanitizer" not in text:
            ours.append((path, text.splitlines()))  # anything else a sanitizer wrote
    for kind, count in sorted(fast_dds.items()):
        print(f"sanitizer reports inside Fast DDS or glibc, set aside: {count} x {kind}")
    if not ours:
        print("sanitizer reports in our code: none")
        return 0
    print(f"sanitizer reports in our code: {len(ours)}", file=sys.stderr)
    for path, report in ours:
        print(f"==== {path}", file=sys.stderr)
        print("\n".join(report[:80]), file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
