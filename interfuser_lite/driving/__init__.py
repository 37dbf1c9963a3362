"""The paper's safety-controller half (its section 3.3): the density map read into objects
(`decode`), the objects tracked and forecast (`tracker`), the free distance along the path
(`safe_distance`), the paper's speed LP (`safety_lp`), the controller that joins them
(`safety_controller`), what an agent drives with (`config`), the agent (`agent`) and where a
drive's time went (`time_budget`). The package imports none of them: import the module you need."""
