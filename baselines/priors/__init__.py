"""The base policies a residual corrects, and the methods that run them alone.

- ``promp``: the object-centric ProMP (fit, conditioning);
- ``nominal``: the ProMP's conditioned mean as a policy, and the ``promp`` method;
- ``bc_policy``: the behaviour-cloning MLP (``BcConfig``, ``BcPolicy``);
- ``bc_training``: its fit to demonstration transitions (``train_bc``);
- ``bc_checkpoint``: its safetensors + JSON files (``save_bc``, ``load_bc``);
- ``bc_method``: the ``bc`` and ``bc-dart`` methods (teacher data, subsets, the saved policy).
"""
