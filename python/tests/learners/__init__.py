"""Learners the tests run as ``anf train --learner-bin`` (numpy only)."""
