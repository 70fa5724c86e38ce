"""dm-control tasks of forearm-sim (installed as ``forearm_sim.tasks``)."""
