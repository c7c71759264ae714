"""The learned swarm controller (PPO, stable-baselines3).

Not built yet: until it is, the server steers vehicles with the guidance law in
``server.control.guidance`` behind the same ``Controller`` interface.
"""
