%YAML:1.0
---
engine:
  max_markerz: 4
