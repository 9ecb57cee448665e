"""The wire format: the messages on every topic (JSON documents validated against ``msgs_json/``), the fast
schema check, reading untrusted files, and junk messages for the fuzzer.

May import: core.
"""
