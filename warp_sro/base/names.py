"""The paper's names of its six methods (Figure 4's legend), and the peers' beside them, defined once: the protocol's table of
methods (``warp_sro.tabular.evaluate.METHODS``) and the study's verdicts read them from here."""

LABELS = {"q": "Q-learning", "sr": "SR-options", "sr-nu": "SR-NU", "sr-ae": "SR-AE", "eigen": "Eigen-options",
          "eigen-nu": "Eigen-NU",
          # the peers beside the paper's (warp_sro.tabular.discovery.PEERS), each with uniform and NU exploration
          "covering": "covering options", "covering-nu": "covering-NU", "betweenness": "betweenness",
          "betweenness-nu": "betweenness-NU", "random": "random sub-goals", "random-nu": "random-NU"}
