"""The search: the paper's GA over plan encodings, the local search that polishes its best
plan, the evaluator that scores a batch of plans (and its compiled kernel), a timeline's
phase scoring, the profiles and a weak engine's greedy seed."""
