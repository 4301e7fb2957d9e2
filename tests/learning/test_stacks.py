"""CDGMP's shipped stacks name their gates; each gate's metadata names its experts."""

from __future__ import annotations

import pytest

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.paths import DATA_ROOT
from comocavs_sumo.learning.checkpoints import GATE_KIND, read_metadata
from comocavs_sumo.learning.stacks import DEFAULT_STACK, STACKS, TAUGHT_DIR, check_stack, stack_gates


def test_v1_is_the_gate_of_each_backbone_and_taught_one_per_training_seed(tmp_path):
    assert stack_gates("v1", "lstm", root=tmp_path) == [tmp_path / "gate_lstm_t1" / "model.zip"]
    for seed in (10, 2, 0, 1):
        gate = tmp_path / TAUGHT_DIR / f"seed{seed}" / "gate_transformer_t1"
        gate.mkdir(parents=True)
        (gate / "model.zip").write_bytes(b"zip")
    assert stack_gates("taught", "transformer", root=tmp_path) == [
        tmp_path / TAUGHT_DIR / f"seed{s}" / "gate_transformer_t1" / "model.zip" for s in (0, 1, 2, 10)
    ]  # by seed, not by name
    assert DEFAULT_STACK == "taught" and stack_gates(None, None, root=tmp_path) == stack_gates(
        "taught", None, root=tmp_path
    )
    with pytest.raises(
        ComocavsError, match=r"taught stack has no gate_mlp_t1 .* \(gate_transformer_t1\), or --stack v1"
    ):
        stack_gates("taught", "mlp", root=tmp_path)
    with pytest.raises(ComocavsError, match=r"stack 'v2' is not a CDGMP stack; allowed: taught, v1"):
        check_stack("v2")
    assert set(STACKS) == {"taught", "v1"}


@pytest.mark.parametrize("stack", STACKS)
@pytest.mark.parametrize("backbone", ["transformer", "lstm", "mlp"])
def test_each_shipped_gate_drives_with_experts_that_ship(stack, backbone):
    """A stack's gates, every backbone, ship with the experts their metadata names (the taught ones: their own
    seed's, one set of experts per seed for the three backbones)."""
    gates = stack_gates(stack, backbone)
    assert len(gates) == (3 if stack == "taught" else 1) and all(g.is_file() for g in gates)
    for gate in gates:
        env = read_metadata(gate, GATE_KIND)["config"]["env"]
        experts = DATA_ROOT / env["experts_dir"]
        if stack == "taught":
            assert experts.resolve() == gate.parent.parent.resolve()
        assert all((experts / f"expert_lane{lane}" / "model.zip").is_file() for lane in (0, 1))
