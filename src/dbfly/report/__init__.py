"""Report tables in the paper's layout (paper numbers beside ours) and plots.

``dbfly.report.tables`` needs pandas; ``dbfly.report.plots`` needs matplotlib (Agg, no display).
"""
