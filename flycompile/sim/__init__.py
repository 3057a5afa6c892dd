"""Simulation on MuJoCo: the compiled MjModel for a purpose (mjmodel), muscle actuation and its compiled step loop,
inverse dynamics, static optimisation, moment arms, the simulation settings (settings) and the one
forward-dynamics loop (forward).  May import: plumbing, spec, model, muscle, motion.
"""
