"""Path sharing between observers: materials, selection probabilities, MIS weights.

See docs/derivations.md for the measure every density here is expressed in.
"""
