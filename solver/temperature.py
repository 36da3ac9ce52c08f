"""Temperature conditions of a campaign: per-dataset mean/min/max and slope of the IMU's own
temperature, and the span over the campaign.  Pure: datasets in, a
:class:`~solver.result_sections.TemperatureSection` out (computed in the solve's scan).

The ``temperature`` section of the result file (and what the page and certificate show as
conditions)::

    {"per_dataset": [{"file", "mean_c", "min_c", "max_c", "slope_c_per_h"}],
     "span_c": max over datasets of max_c - min over datasets of min_c,
     "max_span_c": the limit, "warnings": [str]}

A campaign whose datasets span more than ``max_span_c`` (default 2 deg C) gets a warning:
scale factors and biases of FOG and Q-Flex units move with temperature, so the estimate is an
average over the span.  Datasets without temperatures are left out; a campaign with none has
no section (None).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from solver.campaign import Dataset
from solver.result_sections import DatasetTemperature, TemperatureSection

DEFAULT_MAX_SPAN_C = 2.0
TEMPERATURE_SPAN_NOTE = "temperature spans"  # how the span warning starts (quality reasons)


def dataset_conditions(ds: Dataset) -> DatasetTemperature | None:
    """Mean, min, max and least-squares slope (deg C per hour) of one dataset's temperature."""
    tc = ds.temperature
    if tc is None or tc.size == 0 or not np.all(np.isfinite(tc)):
        return None
    t = ds.times()
    slope = 0.0
    if tc.size > 1:
        tt = t - t.mean()
        slope = float(tt @ (tc - tc.mean()) / (tt @ tt)) * 3600.0
    return DatasetTemperature(ds.name, float(tc.mean()), float(tc.min()), float(tc.max()),
                              slope)


def temperature_section(datasets: Sequence[Dataset], max_span_c: float = DEFAULT_MAX_SPAN_C
                        ) -> TemperatureSection | None:
    """The result's ``temperature`` section, or None when no dataset has temperatures."""
    return section_from_conditions([dataset_conditions(ds) for ds in datasets], max_span_c)


def section_from_conditions(conditions: Sequence[DatasetTemperature | None],
                            max_span_c: float = DEFAULT_MAX_SPAN_C
                            ) -> TemperatureSection | None:
    """:func:`temperature_section` from each dataset's :func:`dataset_conditions` (None for
    a dataset without temperatures): a solve that streams its datasets keeps only these."""
    if not max_span_c > 0:
        raise ValueError(f"max_span_c must be > 0, got {max_span_c!r}")
    n_datasets = len(conditions)
    rows = [r for r in conditions if r is not None]
    if not rows:
        return None
    span = max(r.max_c for r in rows) - min(r.min_c for r in rows)
    warnings = []
    if span > max_span_c:
        hot = max(rows, key=lambda r: r.max_c)
        cold = min(rows, key=lambda r: r.min_c)
        warnings.append(
            f"{TEMPERATURE_SPAN_NOTE} {span:.2f} deg C over the campaign (limit {max_span_c:g} "
            f"deg C; {cold.file} down to {cold.min_c:.2f}, {hot.file} up to "
            f"{hot.max_c:.2f}): the estimate averages temperature-dependent errors")
    missing = n_datasets - len(rows)
    if missing:
        warnings.append(f"{missing} of {n_datasets} datasets have no temperature")
    return TemperatureSection(tuple(rows), float(span), float(max_span_c), tuple(warnings))
