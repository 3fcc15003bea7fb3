"""Camera sources, cloud processing, segmentation, tracking, calibration."""
