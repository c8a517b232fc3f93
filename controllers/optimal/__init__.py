"""Optimal control on Crocoddyl: the torque-limited floor and the preview MPC controller."""
