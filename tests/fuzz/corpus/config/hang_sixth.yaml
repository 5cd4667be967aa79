%YAML:1.0_markers: 2
  max_ast_s: 025
dm--	
ion:
 ue_mÿÿÿÿÿÿÿÿÿÿÿmax_candidates }
fioter:
  poste s}
accel_l_psd: 0
