"""What several test modules share, kept out of the test modules themselves (a test module
never imports another one: tests/test_test_layout.py holds that).

Plain helpers live here, one module per kind; fixtures shared by many modules are in
tests/conftest.py.  Imported as ``helpers.<module>`` (tests/ is on ``sys.path`` through its
conftest.py, as for conftest_pg).
"""
