"""The BDI agent: beliefs, desires, intentions and a logged transition for every step.

Takes percepts (navigation feedback, user decisions) and the clock; gives the
actions to carry out and the transitions λ = (e, B, D, I, a) to record.
"""
