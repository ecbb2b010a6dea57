"""`emberswarm experiment WHICH`: one module an experiment, each a sweep of seeded episodes (emberswarm.sweep)
that writes DIR/summary.json, its tables and figures.

- ``paper``: the paper's evaluation protocol (Table 2, Fig. 5-7, the lambda and swarm-size studies)
- ``comms``: the link study, map modes x loss x latency (docs/COMMS.md)
- ``link_train``: policies trained under a link, flown under it and under the perfect one
- ``ablation``: each option of our reading on and off, as recipe means (docs/RESULTS.md)
- ``sensing``: the seen footprint calibrated on Fig. 7
- ``online``: the distributed trainer's learning curve against the in-process loop
- ``reward_terms``: each policy's return split into the reward's terms
"""
