"""The comparison's output folder is a campaign's: :mod:`solo_gym.campaign.store` (named here too)."""

from solo_gym.campaign.store import (  # noqa: F401
    ERRORS_FILE,
    FORMAT_VERSION,
    RESULTS_FILE,
    SERIES_DIR,
    SeriesError,
    append_line,
    load_all_series,
    load_errors,
    load_records,
    load_series,
    save_error,
    save_result,
    save_series,
    series_path,
)
