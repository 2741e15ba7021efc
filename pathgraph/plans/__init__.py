"""Plans and their check: the planned motion (route, trajectory, feedback law, certificate) and the
independent verifier."""
