"""Errors of a store that cannot be written: one StoreWriteError naming the store, others left as they are."""
import errno
import os

import pytest

from monitor.store import StoreWriteError
from monitor.store.commit import writing


@pytest.mark.parametrize("exc,reason", [
    (OSError(errno.ENOSPC, "No space left on device", "/s/_staging/x"), "full"),
    (OSError(errno.EDQUOT, "Disk quota exceeded"), "full"),
    (OSError(errno.EROFS, "Read-only file system", "/s/_lock"), "read-only"),
    (PermissionError(errno.EACCES, "Permission denied", "/s/windows"), "read-only"),
    (OSError(f"IOError: {os.strerror(errno.ENOSPC)}. Detail: [errno 28]"), "full"),  # Arrow's text alone
])
def test_a_full_or_read_only_store_is_one_error_naming_it(exc, reason):
    with pytest.raises(StoreWriteError) as caught, writing("/s"):
        raise exc
    assert caught.value.reason == reason and str(caught.value).startswith("cannot write the results store /s")
    assert str(caught.value).count("\n") == 0


@pytest.mark.parametrize("exc", [
    OSError(errno.ENOSPC, "No space left on device", "/elsewhere/alerts.jsonl"),  # not the store's file
    OSError(errno.ENOSPC, "No space left on device", "/s2/x"),  # nor is this
    OSError(errno.EIO, "Input/output error", "/s/x"),  # not a full or read-only store
    FileNotFoundError(errno.ENOENT, "No such file or directory", "/s/x"),
])
def test_other_errors_are_left_as_they_are(exc):
    with pytest.raises(type(exc)) as caught, writing("/s"):
        raise exc
    assert not isinstance(caught.value, StoreWriteError)
