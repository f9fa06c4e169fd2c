"""``rfcompass demo``: every service on this machine and one fetch task (:mod:`.cli`).

What its evaluation side sees of the fetch — task states, the simulated truth, a schema check of
every message — is :mod:`.watch`, which the experiments measure with too.
"""
