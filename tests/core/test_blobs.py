"""The blob store's contract (app.core.blobs) on both back ends: a directory, and a real S3
endpoint over HTTP (moto's server mode, for the scaled-out backend)."""

from __future__ import annotations

import os

import pytest

from app.core.blobs import BlobMissingError, LocalBlobs, blob_store, check_key
from tests.conftest import SQLITE


@pytest.fixture
def store(backend, backend_env, tmp_path, monkeypatch):
    if backend == SQLITE:
        return LocalBlobs(tmp_path / "blobs")
    for name, value in backend_env.items():  # boto3 reads its endpoint from the environment
        if name.startswith("AWS_"):
            monkeypatch.setenv(name, value)
    return blob_store(tmp_path, backend_env["TPMS_BLOB_URL"])


def test_a_blob_reads_back_is_replaced_whole_and_is_gone_after_delete(store):
    store.put("a/one.bin", b"first")
    assert store.get("a/one.bin") == b"first" and store.exists("a/one.bin")
    store.put("a/one.bin", b"second, longer")
    assert store.get("a/one.bin") == b"second, longer", "a put replaces the blob whole"
    store.delete("a/one.bin")
    store.delete("a/one.bin")  # twice: not an error
    assert not store.exists("a/one.bin")
    with pytest.raises(BlobMissingError, match=r"blob a/one\.bin is missing"):
        store.get("a/one.bin")
    with pytest.raises(BlobMissingError, match=r"blob a/one\.bin is missing"):
        store.open("a/one.bin")


def test_a_large_file_streams_in_and_out_and_keys_list_by_prefix(store, tmp_path):
    data = os.urandom(9 << 20)  # past boto3's 8 MB multipart threshold
    source = tmp_path / "big.bin"
    source.write_bytes(data)
    store.put_file("big/x.bin", source)
    assert source.exists(), "the local file stays"
    store.put("other/y.bin", b"y")
    with store.open("big/x.bin") as reader:
        pieces = []
        while piece := reader.read(1 << 20):
            pieces.append(piece)
    assert b"".join(pieces) == data, "streamed back byte for byte"
    assert list(store.keys("big/")) == ["big/x.bin"]
    assert sorted(store.keys()) == ["big/x.bin", "other/y.bin"]


def test_a_failed_local_write_leaves_neither_a_blob_nor_a_temp_file(tmp_path):
    store = LocalBlobs(tmp_path / "blobs")
    with pytest.raises(FileNotFoundError):
        store.put_file("a/b.bin", tmp_path / "missing")
    assert list((tmp_path / "blobs").rglob("*")) == [tmp_path / "blobs" / "a"], "no half blob"


@pytest.mark.parametrize("key", ["", "/abs", "a//b", "../up", "a/../b", "a b", "a/./b"])
def test_a_key_outside_the_store_or_of_odd_characters_is_refused(key):
    with pytest.raises(ValueError, match="a blob key is"):
        check_key(key)


def test_the_url_must_name_an_s3_bucket(tmp_path):
    with pytest.raises(ValueError, match="TPMS_BLOB_URL must be s3://bucket"):
        blob_store(tmp_path, "file:///tmp/x")
    assert isinstance(blob_store(tmp_path, None), LocalBlobs)
