"""A resume against another served model is refused: policy=remote's fingerprint carries the handshake."""
import pytest
from dbfly.evaluation.from_config import model_identity
from dbfly.evaluation.run_guard import FingerprintMismatch, check_fingerprint
from dbfly.policy.baselines import FixedPolicy
from dbfly.policy.remote import RemotePolicy
from dbfly.serve.server import PolicyServer, ServeSettings
from dbfly.serve.served import ServedPolicy


def _served_identity(model: dict) -> dict:
    srv = PolicyServer(ServeSettings(port=0))
    port = srv.start()
    try:
        srv.set_ready(ServedPolicy(FixedPolicy(), model=model))
        return model_identity(None, policy=RemotePolicy(f"ws://127.0.0.1:{port}", retries=0))
    finally:
        srv.stop()


def test_remote_identity_names_the_served_model_and_a_resume_against_another_is_refused(tmp_path):
    a = _served_identity({"name": "tiny", "revision": "aaa"})
    b = _served_identity({"name": "tiny", "revision": "bbb"})
    assert a["served"]["model"] == {"name": "tiny", "revision": "aaa"} and a["served"]["policy"] == "fixed"
    fp = {"policy": {"name": "remote"}, "model": a}
    check_fingerprint(tmp_path, fp)
    (tmp_path / "records" / "test.jsonl").write_text('{"id": "e", "split": "test"}\n')
    with pytest.raises(FingerprintMismatch, match=r"model\.served\.model\.revision: 'aaa' -> 'bbb'"):
        check_fingerprint(tmp_path, {**fp, "model": b})


def test_a_local_baseline_has_no_model_identity():
    from omegaconf import OmegaConf

    assert model_identity(OmegaConf.create({"policy": {"name": "fixed"}}), policy=FixedPolicy()) is None
