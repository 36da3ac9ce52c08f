"""Campaign directories (the ``benchd-campaign/1`` contract): strict reading, atomic writing.

Layout of a campaign directory::

    campaign.json      format tag, IMU, site, sample kind and rate, plates, noise model,
                       initial calibration, datasets [{"file": "ds01.csv", "plate": "<name>"}]
    ds01.csv ...       header ``t,gx,gy,gz,ax,ay,az``; t in s from the dataset start;
                       optionally a last column ``temp_c`` (IMU temperature, deg C)
    ds01.npy ...       optional binary copy of a CSV (same columns, structured float64),
                       listed as the dataset's ``binary`` {file, sha256, csv_sha256}; read
                       instead of the CSV only while the CSV still has ``csv_sha256``

Optional ``noise_report`` (extension): a ``benchd-noise/1`` report of the IMU's static run,
as a file name relative to the campaign directory or the document inline; it gives the
noise model's ARW, VRW and bias terms (``noise`` keeps the plate repeatability).  ``noise``
may carry the bias terms itself (``gyro_bias_instability_deg_per_h`` ... see docs/formats.md).

Extension files (e.g. the simulator's ``truth.json``) may sit beside campaign.json; unknown
JSON keys are accepted so that the contract can be extended without breaking readers.

Every problem with the input raises :class:`CampaignError` naming the file and the line or
field and what is allowed.  This module is the contract's entry point; the work is done by

- :mod:`solver.io.fields`: typed JSON field readers (and :class:`CampaignError`);
- :mod:`solver.io.campaign_header`: :class:`CampaignHeader`, campaign.json but datasets;
- :mod:`solver.io.campaign_directory`: the directory read once, :class:`DatasetEntry`
  per dataset, :func:`read_dataset` (one file read once, checked, with its sha256);
- :mod:`solver.io.dataset_csv` and :mod:`solver.io.dataset_npy`: the dataset files;
- :mod:`solver.io.campaign_writer`: :func:`write_campaign` (atomic) and campaign.json.
"""

from __future__ import annotations

import hashlib
import os

from solver.campaign import Campaign
from solver.io.campaign_directory import (
    BinaryCopy,
    CampaignDirectory,
    DatasetEntry,
    load_json,
    open_directory,
    parse_document,
    read_dataset,
    resolve_noise_report,
)
from solver.io.campaign_header import (
    CAMPAIGN_FILE,
    FORMAT,
    CampaignHeader,
    parse_calibration,
    parse_site,
    site_to_dict,
)
from solver.io.campaign_writer import campaign_to_dict, dataset_file_names, write_campaign
from solver.io.dataset_csv import (
    COLUMNS,
    HEADER,
    MIN_DURATION_S,
    TEMP_COLUMN,
    TIME_TOLERANCE,
    dataset_csv_bytes,
    parse_csv_fast,
    read_dataset_csv,
)
from solver.io.dataset_npy import (
    BINARY_SUFFIX,
    binary_file_name,
    dataset_npy_bytes,
    read_dataset_npy,
)
from solver.io.fields import CampaignError

__all__ = [
    "BINARY_SUFFIX", "CAMPAIGN_FILE", "COLUMNS", "FORMAT", "HEADER", "MIN_DURATION_S",
    "TEMP_COLUMN", "TIME_TOLERANCE", "BinaryCopy", "CampaignDirectory", "CampaignError",
    "CampaignHeader", "DatasetEntry", "binary_file_name", "campaign_digests",
    "campaign_to_dict", "dataset_csv_bytes", "dataset_file_names", "dataset_npy_bytes",
    "load_json", "open_directory", "parse_calibration", "parse_csv_fast", "parse_document",
    "parse_site", "read_campaign", "read_dataset", "read_dataset_csv", "read_dataset_npy",
    "resolve_noise_report", "site_to_dict", "write_campaign",
]


def read_campaign(directory: str | os.PathLike[str]) -> Campaign:
    """Read and validate a campaign directory, every file once.  Dataset names are the
    file names of campaign.json (e.g. ``"ds01.csv"``).  :func:`solver.io.stream.open_campaign`
    reads the datasets only when a solve visits them."""
    d = open_directory(directory)
    sample_kind, rate = d.header.sample_kind, d.header.sample_rate_hz
    return d.header.campaign(tuple(read_dataset(d.root, e, sample_kind, rate)[0]
                                   for e in d.entries))


def campaign_digests(directory: str | os.PathLike[str]) -> list[dict[str, str]]:
    """sha256 of campaign.json, of every dataset file it lists and of its noise report file,
    in that order (the files are hashed, not parsed; a solve gets the same list from its
    own reads, :meth:`CampaignDirectory.inputs`)."""
    d = open_directory(directory)
    shas = []
    for e in d.entries:
        h = hashlib.sha256()
        with (d.root / e.file).open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        shas.append(h.hexdigest())
    return d.inputs(shas)
