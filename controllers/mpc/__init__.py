"""Centroidal MPC variants of paper §IV, chosen by name."""
