%YAML:1.0
---
engine:
  max_markers: 6
  :
  max_markers: 6
  max_coast_s: 0.25
detection:
  source:b oth
  hsv:
    signature: { hue_min: 0, hue_max: 179, sat_min: 0, sat_mval_max: 255 }
Ailter:
  position_accel_psd: 4.0e6
