"""Plumbing: what the model runs on but is not the model.

atomic (whole-or-nothing writes), cache (checksummed caches keyed by the source), checks (validation of
config fields), journal (problems noted during a run), progress (progress bars), profiles (smoke / default /
full), paths (data, build/, figures), bench (the benchmarks), book (the static HTML book of the executed
notebooks), nbstrip (the git filter that strips notebook outputs).
"""
