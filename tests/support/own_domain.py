"""A DDS domain id of this test process alone.

Tests run side by side (ctest -j), so an id derived from the pid alone can
be another test's (pids 200 apart). A domain is claimed by an exclusive lock
on a file in the temporary folder, which the kernel releases when the
process exits; the C++ tests claim theirs the same way
(tests/support/own_domain.hpp), so neither kind collides.
"""
import fcntl
import os
import tempfile

_held = None


def own_domain():
    global _held
    if _held is not None:
        return _held[0]
    folder = os.path.join(tempfile.gettempdir(), "landmarc-test-domains")
    os.makedirs(folder, exist_ok=True)
    start = os.getpid() % 200
    for i in range(200):
        domain = 20 + (start + i) % 200
        fd = os.open(os.path.join(folder, f"{domain}.lock"), os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held = (domain, fd)  # kept open: the lock lasts as long as the process
        return domain
    return 20 + start  # every domain taken: the pid's own
