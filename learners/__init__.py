"""Learners: the plugin contract, registry, GMM numerics, dataset, evaluation, statistics."""
