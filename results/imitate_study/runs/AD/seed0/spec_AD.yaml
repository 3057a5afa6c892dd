# Passive condition AD (armature + damping) of the imitation study, written by flycompile.rl.study.
# Values: Özdil, Ning et al. 2025, MuJoCo variants (FlyMimic), as listed in the README of the data released with the paper.
extends: ../../../../../specs/drosophila/foreleg.yaml
joints:
- name: thorax_coxa
  dofs:
  - name: joint_LFCoxa_yaw
    axis:
    - 1.0
    - 0.0
    - 0.0
    range:
    - -0.5970218770411773
    - 0.27453292519909944
    default: 0.17453292516561536
    positive: abduction
    clamped: true
    stiffness: 0.0
    spring_ref: -0.11
    damping: 0.02
    armature: 0.0005
  - name: joint_LFCoxa_pitch
    axis:
    - 0.0
    - 1.0
    - 0.0
    range:
    - -0.5782672028907907
    - 0.7375110184370054
    default: 0.43571219028535296
    positive: remotion
    clamped: true
    stiffness: 0.0
    spring_ref: 0.35
    damping: 0.02
    armature: 0.0005
  - name: joint_LFCoxa_roll
    axis:
    - 0.0
    - 0.0
    - 1.0
    range:
    - 0.1436403926571528
    - 0.6235987755982987
    default: 0.26141587606909683
    positive: posterior rotation
    clamped: true
    stiffness: 0.0
    spring_ref: 0.5
    damping: 0.02
    armature: 0.0005
- name: coxa_trochanter
  dofs:
  - name: joint_LFTrochanter_yaw
    axis:
    - 1.0
    - 0.0
    - 0.0
    range:
    - -1.196123462858196
    - 0.2745329227187855
    default: -0.40814623002842204
    positive: femur adduction
    clamped: true
    stiffness: 0.0
    spring_ref: -0.1
    damping: 0.02
    armature: 0.0005
  - name: joint_LFTrochanter_pitch
    axis:
    - 0.0
    - 1.0
    - 0.0
    range:
    - -3.2415926534714785
    - -1.216808372274034
    default: -2.3879959645517985
    positive: extension
    clamped: true
    stiffness: 0.0
    spring_ref: -2.8
    damping: 0.02
    armature: 0.0005
  - name: joint_LFTrochanter_roll
    axis:
    - 0.0
    - 0.0
    - 1.0
    range:
    - -0.2745329251865572
    - 1.3837495659465573
    default: 0.17015948733009978
    positive: medial rotation
    clamped: true
    stiffness: 0.0
    spring_ref: 0.0
    damping: 0.02
    armature: 0.0005
- name: femur_tibia
  dofs:
  - name: joint_LFTibia_pitch
    axis:
    - 0.0
    - 1.0
    - 0.0
    range:
    - 0.47886379628297093
    - 2.502116485278066
    default: 1.8621882336270783
    positive: flexion
    clamped: true
    stiffness: 0.0
    spring_ref: 2.0
    damping: 0.02
    armature: 0.0005
