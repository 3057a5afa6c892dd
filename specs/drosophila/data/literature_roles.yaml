# Literature roles of the muscles of the Drosophila melanogaster left foreleg, by their names in
# source/flymimic_best_combined.osim (and foreleg.yaml, fly.yaml, foreleg_fitted*.yaml).
# Read by the `momentarms` experiment (the sign table's literature_role column) for every spec in this folder, and
# by generators/make_foreleg.py (the declared actions of foreleg.yaml).
#   role:     the role as the source table writes it, verbatim
#   number:   Miller numbering, where the source gives one
#   declared: the roles foreleg.yaml declares as actions (the generator's reading of `role`; a rotator's direction
#             is read from the muscle's name, the sources give no sign convention)
source: "Soler et al. 2004; Azevedo et al. 2024"
note: "verbatim from the table 'Muscle groups (Miller numbering; roles from Soler et al. 2004, Azevedo et al. 2024)' of the data README distributed with the FlyMimic model (Özdil, Ning et al. 2025); signs are to be checked against the model, not assumed"
muscles:
  LFC_tergopleural_promotor_a: {number: 28a, role: coxa promotion (swing), declared: [promotion]}
  LFC_tergopleural_promotor_b: {number: 28b, role: coxa promotion (swing), declared: [promotion]}
  LFC_pleural_remotor_and_abductor: {number: "29", role: coxa remotion and abduction (stance onset), declared: [remotion, abduction]}
  LFC_pleural_promotor: {number: "30", role: coxa promotion (swing), declared: [promotion]}
  LFC_sternal_anterior_rotator: {number: "31", role: coxa rotation, declared: [anterior rotation]}
  LFC_sternal_posterior_rotator: {number: "32", role: coxa remotion/rotation (stance), declared: [remotion, posterior rotation]}
  LFC_sternal_adductor: {number: "33", role: coxa adduction, declared: [adduction]}
  LFF_trochanter_flexor_a: {role: trochanter flexion, declared: [trochanter flexion]}
  LFF_trochanter_flexor_b: {role: trochanter flexion, declared: [trochanter flexion]}
  LFF_accesory_trochanter_flexor: {role: trochanter flexion, declared: [trochanter flexion]}
  LFF_sterno-tergo-trochanter_extensor_a: {role: trochanter extension, declared: [trochanter extension]}
  LFF_sterno-tergo-trochanter_extensor_b: {role: trochanter extension, declared: [trochanter extension]}
  LFF_trochanter_extensor: {role: trochanter extension, declared: [trochanter extension]}
  LFTibia_flex_93434: {role: tibia flexion, declared: [tibia flexion]}
  LFTibia_extensor_93932: {role: tibia extension, declared: [tibia extension]}
