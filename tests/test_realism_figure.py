"""The layout of docs/realism/harmonics_by_zenith.png (issue 14): six panels
in one 2574 × 407 row with 6.5 pt text boxes over the data became a 2 × 3
grid, its numbers in the titles and one legend below the panels."""

import matplotlib.image as mpimg

from eascal.studies.realism import HARMONICS_PANELS, harmonics_study


def test_harmonics_figure_is_a_readable_grid_regression_one_row(tmp_path):
    numbers = harmonics_study(tmp_path, n_events=3_000)
    height, width = mpimg.imread(numbers["figure"]).shape[:2]
    # A 2 × 3 grid of ~4.7 × 4.3 in panels: wider than tall, but not a strip
    # (the one row was 6.3 times as wide as tall).
    assert 1.2 < width / height < 2.0, (width, height)
    assert set(numbers["scenarios"]) == set(HARMONICS_PANELS)
