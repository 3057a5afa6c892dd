"""Results of a run: ``tables`` (one number format, CSV in and out), ``figures`` (one PNG writer), ``replay_files``
(a replay results folder read back), ``report`` (the HTML page).  May import: plumbing, spec, model, motion, sim.
"""
