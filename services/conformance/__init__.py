"""Conformance kit: does a running stage keep the wire contract and behave as ours does?

``rfcompass conformance STAGE`` plays a recording of the demo's traffic (package data, made by
``tools/make_conformance_recording.py``) to a stage running alone on a mesh and reports one row
per check (``docs/conformance.md``). The checks are pure (:mod:`.checks`, :mod:`.scenario`);
:mod:`.driver` moves the bytes over Zenoh.
"""
