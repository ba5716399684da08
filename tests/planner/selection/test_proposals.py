"""SamplerConfig.proposals: "antipodal" puts geometric antipodal grasps in place of the prior's
samples (the gap benchmark's measure of the prior); the default is the prior's, as before."""

import numpy as np
import pytest
import torch

from planner.grasp.labels import antipodal_candidates
from planner.selection import SamplerConfig, Selector
from planner.selection.sampler import GuidedSampler
from planner.selection.scene_base import GEOMETRIC_CONE_DEG

SMALL = dict(pairs=16, k=2, mcmc=2, seed=5)


@pytest.fixture(scope="module")
def cup():
    return Selector("cup")


class NoEps:
    """The cup's prior with its network forbidden: only the representation is used."""

    def __init__(self, prior):
        self.prior = prior

    def __getattr__(self, name):
        if name == "eps":
            raise AssertionError("the prior's network was called")
        return getattr(self.prior, name)


def test_default_is_the_prior_and_unknown_proposals_are_refused():
    assert SamplerConfig().proposals == "prior"
    with pytest.raises(ValueError, match="proposals must be one of prior, antipodal"):
        SamplerConfig(proposals="uniform")


def test_antipodal_proposals_are_the_generators_grasps(cup):
    s = GuidedSampler(cup.ctx, NoEps(cup.prior), cup.ik, feats=cup.sampler.feats,
                      grasp_object=cup.labeler.obj)  # fmt: skip
    # no energy steps (noebm): the output grasps are the generator's own
    out = s.run(SamplerConfig(mode="noebm", proposals="antipodal", **SMALL))
    N = SMALL["pairs"]
    rng = np.random.default_rng([SMALL["seed"], 2])
    G = antipodal_candidates(cup.labeler.obj, 2 * N, rng, cone_deg=GEOMETRIC_CONE_DEG)
    assert len(G) == 2 * N and out.evaluations == 0
    got = torch.cat([out.G_pk, out.G_pl]).numpy()
    assert np.abs(got - G).max() < 1e-5
    # the same handover samples as the prior's run of the seed (the torch draws are kept)
    ref = cup.sampler.run(SamplerConfig(mode="noebm", **SMALL))
    assert torch.equal(out.ho, ref.ho) and ref.evaluations == 10  # the prior's T steps
    # full: the energies move them without the prior (2 x 2 guided steps, no eps)
    full = s.run(SamplerConfig(mode="full", proposals="antipodal", **SMALL))
    moved = torch.cat([full.G_pk, full.G_pl]).numpy()
    assert full.evaluations == 0 and np.isfinite(moved).all()
    assert (
        0 < np.abs(moved - G).max()
        and np.linalg.norm(moved[:, :3, 3] - G[:, :3, 3], axis=1).max() < 0.2
    )


def test_selector_passes_the_option_through(cup):
    sel = cup.select(SamplerConfig(mode="full", proposals="antipodal", **SMALL))
    assert sel.settings["proposals"] == "antipodal" and sel.n == SMALL["pairs"]
    assert "proposals" not in cup.select(SamplerConfig(mode="full", **SMALL)).settings
