%YAML:1.0_markers: 2
  max_coast_s: 025
d---	
ion:
 ue_mmax_candidates }
filter:
  postes }
filter:
  position_accel_psd: 0
