"""The bins frame: rows with integer times become the frame of rows with timestamps."""
import numpy as np
import pandas as pd

from monitor.detection.evidence import bins_frame


def test_bins_frame_makes_integer_times_utc_timestamps_to_the_nanosecond():
    ns = [1709251212700000000, 1709254812700000123]  # the second is not a multiple of a microsecond
    rows = [{"belt_id": "b1", "bin_start": t - 12700000000, "t_first": t, "t_last": t + 300 * 10**9, "risk": r,
             "cause": c, "complete": True} for t, r, c in zip(ns, (0.1, np.nan), (None, "degumming"))]
    stamped = [row | {k: pd.Timestamp(row[k], tz="UTC") for k in ("bin_start", "t_first", "t_last")} for row in rows]
    frame = bins_frame(rows)
    pd.testing.assert_frame_equal(frame, pd.DataFrame(stamped))
    assert str(frame["t_first"].dtype) == "datetime64[ns, UTC]" and frame["t_first"].iloc[1].value == ns[1]
    assert bins_frame([]).empty
