# A tiny two-segment leg for tests and the golden-file check. Numbers are made up (estimated), not anatomy.
flycompile: 1
name: two_link
description: Two hinged segments on a fixed base, one two-DoF joint and one one-DoF joint, three muscles.
units: {length: mm, mass: g, time: s, angle: deg, force: uN}
gravity: [0, 0, -9806.65]
provenance: {kind: estimated, source: "synthetic test spec"}
bodies:
  - name: base
    parent: ground
    mass: 1.0e-4
    com: [0, 0, 0]
    inertia: [1.0e-6, 1.0e-6, 1.0e-6, 0, 0, 0]
    frame: {translation: [0, 0, 1.0], rotation_xyz: [0, 0, 10]}
  - name: upper
    parent: base
    mass: 1.0e-5
    com: [0, 0, -0.2]
    inertia: [2.0e-7, 2.0e-7, 3.0e-8, 0, 0, 0]
  - name: lower
    parent: upper
    mass: 5.0e-6
    com: [0, 0, -0.2]
    inertia: [1.0e-7, 1.0e-7, 1.0e-8, 0, 0, 0]
  - name: tip
    parent: lower
    mass: 1.0e-6
    com: [0, 0, 0]
    inertia: [1.0e-9, 1.0e-9, 1.0e-9, 0, 0, 0]
    frame: {translation: [0, 0, -0.4]}
joints:
  - name: hip
    parent: base
    child: upper
    parent_frame: {translation: [0.1, 0.2, 0.0], rotation_xyz: [5, 0, 0]}
    dofs:
      - {name: hip_pitch, axis: [0, 1, 0], range: [-60, 60], default: 10, positive: extension,
         stiffness: 0.4, damping: 0.02, armature: 5.0e-4}
      - {name: hip_roll, axis: [1, 0, 0], range: [-30, 45], default: 0, positive: abduction,
         stiffness: 0.4, damping: 0.02, armature: 5.0e-4}
  - name: knee
    parent: upper
    child: lower
    parent_frame: {translation: [0, 0, -0.5]}
    child_frame: {translation: [0, 0, 0.02], rotation_xyz: [0, 0, 3]}
    dofs:
      - {name: knee_pitch, axis: [0, 1, 0], range: [0, 150], default: 90, positive: flexion,
         damping: 0.02, armature: 5.0e-4}
muscles:
  - name: hip_flexor
    group: hip
    path:
      - {body: base, pos: [0.2, 0.25, 0.1]}
      - {body: upper, pos: [0.05, 0.0, -0.15]}
    max_isometric_force: 10.0
    optimal_fiber_length: 0.15
    tendon_slack_length: 0.05
    max_contraction_velocity: 40
    activation_time_constant: 1.0e-4
    deactivation_time_constant: 4.0e-4
    fiber_damping: 0.001
    minimum_activation: 1.0e-4
    actions: [{dof: hip_pitch, direction: negative, role: flexion, source: "sign checked on the model (-dL/dq)"}]
  - name: hip_extensor
    group: hip
    path:
      - {body: base, pos: [0.0, 0.25, 0.1]}
      - {body: base, pos: [-0.05, 0.2, -0.02]}
      - {body: upper, pos: [-0.05, 0.0, -0.15]}
    pcsa: 0.002
    specific_tension: 5000
    optimal_fiber_length: 0.15
    tendon_slack_length: 0.04
    max_contraction_velocity: 40
    pennation_angle: 5
    actions: [{dof: hip_pitch, direction: positive, role: extension, source: "sign checked on the model (-dL/dq)"}]
  - name: knee_flexor
    group: knee
    path:
      - {body: upper, pos: [-0.03, 0.0, -0.3]}
      - {body: lower, pos: [-0.03, 0.0, -0.08]}
    max_isometric_force: {value: 5.0, provenance: estimated, source: "made up"}
    optimal_fiber_length: 0.2
    tendon_slack_length: 0.1
    actions: [{dof: knee_pitch, direction: positive, role: flexion, source: "sign checked on the model (-dL/dq)"}]
landmarks:
  - {name: tip, body: tip, pos: [0, 0, 0]}
