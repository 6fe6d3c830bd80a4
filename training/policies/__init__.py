"""The frontier policy of the paper (Table 1) for sb3-contrib MaskablePPO.

* ``policy.FrontierPolicy``: the MaskableActorCriticPolicy subclass (``attention`` = paper,
  ``concat`` = the Section 5.6 ablation), plus ``build_policy`` and ``parameter_table``;
* ``extractor``: the shared CNN / map encoder / frontier embedding (SB3 features extractor);
* ``heads``: actor and critic heads (SB3 ``mlp_extractor``) and the scorer (``action_net``);
* ``layers``: the batched, masked building blocks;
* ``toy_env``: a stand-in env with the real spaces, for tests and benchmarks.
"""
