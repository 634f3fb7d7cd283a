"""The loop identity in Python against the Rust one (`ctc plant-description`)."""

import os
import subprocess
import tomllib

from ctc_plant.identity import TRUNCATED, Identity, parameter_hash, parameter_string, rust_display

CHAIN = [("m1", 1.0), ("m2", 1.0), ("m3", 1.0), ("k", 100.0), ("d", 10.0), ("l23", 0.5), ("g", 9.81)]


def rust_identity(scenario, *assignments):
    command = [os.environ["CTC"], "plant-description", scenario]
    for a in assignments:
        command += ["--set", a]
    out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return [tuple(kv) for kv in tomllib.loads(out)["identity"]]


def test_rust_display_prints_as_rust_does():
    assert [rust_display(x) for x in (0.001, 100.0, 1e-7, 2.5e21, -0.0, float("inf"))] == [
        "0.001",
        "100",
        "0.0000001",
        "2500000000000000000000",
        "-0",
        "inf",
    ]


def test_the_chains_identity_is_the_rust_plants():
    entries = [("model", "chain"), ("coordinates", "relative"), ("sizes", "n=3,m=1,l=1"), ("h", "0.001")]
    python = Identity.of_parameters(entries, CHAIN).attributes()
    assert python == rust_identity("canonical")
    # Another mass changes the listed parameter and the hash.
    heavier = dict(CHAIN) | {"m3": 1.3}
    other = rust_identity("canonical", "plant.model.m3=1.3")
    assert Identity.of_parameters(entries, list(heavier.items())).attributes() == other


def test_a_urdfs_parameters_are_cut_to_one_attribute_and_the_hash_covers_the_rest():
    attributes = rust_identity("machines/gantry-crane-3d")
    identity = Identity.of_attributes(attributes)
    assert identity.attributes() == attributes
    assert identity.parameters.endswith(TRUNCATED) and len(identity.parameters) <= 256
    heavy = [(k, v) for k, v in CHAIN]
    assert parameter_string(heavy) == ";".join(f"model.{k}={rust_display(v)}" for k, v in heavy)
    # A difference beyond the listed entries shows in the hash only.
    assert identity.differences(identity.parameters, "0" * 16) == [
        f"parameters beyond the listed ones differ (model-hash {'0' * 16} there, {identity.hash} here)"
    ]
    assert identity.differences(identity.parameters, identity.hash) == []


def test_differences_name_each_parameter():
    entries = [("model", "chain")]
    ours = Identity.of_parameters(entries, CHAIN)
    theirs = dict(CHAIN) | {"k": 120.0}
    their = Identity.of_parameters(entries, list(theirs.items()))
    assert ours.differences(their.parameters, their.hash) == ["model.k is 120 there, 100 here"]
    assert parameter_hash(CHAIN) != parameter_hash(list(theirs.items()))
