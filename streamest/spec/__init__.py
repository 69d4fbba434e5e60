"""What a model file declares (states, effect terms, priors, tuning): read once, for both estimators."""
