pytest_plugins = ['injector_sim.testing']
