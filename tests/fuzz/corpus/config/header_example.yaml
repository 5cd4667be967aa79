%YAML:1.0
---
engine:
  max_markers: 6
  max_coast_s: 0.25
detection:
  source: both
  hsv:
    signature: { hue_min: 0, hue_max: 179, sat_min: 0, sat_max: 60, val_min: 60, val_max: 255 }
filter:
  position_accel_psd: 4.0e6
