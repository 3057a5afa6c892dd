"""Simulation on MuJoCo: the compiled MjModel for a purpose (mjmodel), muscle actuation and its compiled step loop,
inverse dynamics, static optimisation, moment arms, the simulation settings (settings), the one
forward-dynamics loop (forward) and the replay pipeline ID → SO → FD on a Motion (replay).  May import: plumbing, spec, model, muscle, motion.
"""
