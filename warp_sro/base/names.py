"""The paper's names of its six methods (Figure 4's legend), defined once: the protocol's table of
methods (``warp_sro.tabular.evaluate.METHODS``) and the study's verdicts read them from here."""

LABELS = {"q": "Q-learning", "sr": "SR-options", "sr-nu": "SR-NU", "sr-ae": "SR-AE", "eigen": "Eigen-options",
          "eigen-nu": "Eigen-NU"}
