"""Files of the solver: campaign directories, result files, text tables.

``solver.io.files`` holds the generic crash-safe write helpers; ``solver.io.campaign`` the
``benchd-campaign/1`` directory; ``solver.io.result`` the ``benchd-result/1`` file;
``solver.io.tables`` the readable tables.  Imports run one way: numerics (``solver.*``) never
import ``solver.io``; ``solver.io`` imports the numerics; ``solver.cli`` imports both.
"""
