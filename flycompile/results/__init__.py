"""Results of a run: number formatting and tables, figures, the run folder, the HTML report.
May import: plumbing, spec, model, motion, sim.
"""
