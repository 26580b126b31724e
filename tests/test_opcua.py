"""The OPC UA settings checks (procrl_runtime.opcua) and the certificate command
(procrl.certificate).

Everything here runs before anything connects: the security settings and their files,
the user credentials, the refusal of secrets on the command line, node id syntax, and
the certificate pairs ``make_certificate`` writes. No network.
"""

from __future__ import annotations

import re
import socket
import stat
import sys
import warnings
from pathlib import Path

import pytest

from procrl_runtime.certificate import cli
from procrl_runtime.opcua import (
    PASSWORD_ENV,
    USER_ENV,
    OpcUaSettingsError,
    Security,
    certificate_der,
    certificate_uri,
    credentials,
    fingerprint,
    load_certificate,
    make_certificate,
    node_ids,
    refuse_secrets_on_command_line,
    same_secret,
)

FINGERPRINT = re.compile(r"[0-9A-F]{2}(:[0-9A-F]{2}){31}")  # SHA-256: 32 hex pairs
NONE = {"policy": "none", "mode": "SignAndEncrypt"}
HOST = socket.gethostname()


@pytest.fixture(scope="module")
def pairs(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """Two client pairs and a server pair: (certificate, key) each."""
    folder = tmp_path_factory.mktemp("pki")
    return {
        "a": make_certificate(folder / "a", role="client", name="t"),
        "b": make_certificate(folder / "b", role="client", name="other"),
        "server": make_certificate(folder / "server", role="server", name="plant"),
    }


def secure(certificate: Path | str | None, key: Path | str | None, **more) -> dict:
    return {
        "policy": "Basic256Sha256",
        "mode": "SignAndEncrypt",
        "certificate": None if certificate is None else str(certificate),
        "private_key": None if key is None else str(key),
        **more,
    }


def uri_of(cert: Path) -> str | None:
    return certificate_uri(load_certificate(str(cert), "security.certificate"))


# --- certificates -----------------------------------------------------------------------


def test_make_certificate_writes_a_der_certificate_and_a_private_key_only_for_the_owner(
    pairs,
):
    cert, key = pairs["a"]
    assert (cert.name, key.name) == ("a.der", "a.pem") and cert.is_file() and key.is_file()
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
    assert key.read_bytes().startswith(b"-----BEGIN")
    assert uri_of(cert) == f"urn:{HOST}:procrl:t"
    der = certificate_der(str(cert), "security.certificate")
    assert der == cert.read_bytes()  # written as DER
    assert FINGERPRINT.fullmatch(fingerprint(der))
    assert fingerprint(der) != fingerprint(pairs["b"][0].read_bytes())


def test_the_application_uri_is_read_from_the_certificate(pairs):
    cert, key = pairs["server"]
    settings = Security.from_config(secure(cert, key))
    assert settings.secure
    assert settings.application_uri() == f"urn:{HOST}:procrl:plant"
    assert Security.from_config(NONE).application_uri() is None


def test_fingerprint_is_the_sha256_in_colon_separated_pairs():
    assert fingerprint(b"") == (
        "E3:B0:C4:42:98:FC:1C:14:9A:FB:F4:C8:99:6F:B9:24:"
        "27:AE:41:E4:64:9B:93:4C:A4:95:99:1B:78:52:B8:55"
    )


def test_make_certificate_refuses_an_unknown_role(tmp_path):
    with pytest.raises(OpcUaSettingsError, match="role='foo' must be client or server"):
        make_certificate(tmp_path / "x", role="foo", name="t")
    assert list(tmp_path.iterdir()) == []


# --- security settings ------------------------------------------------------------------


def test_policy_none_needs_no_files():
    settings = Security.from_config(NONE)
    assert not settings.secure and settings.certificate is None


def test_a_matching_pair_with_the_optional_files_passes(pairs, tmp_path):
    cert, key = pairs["a"]
    settings = Security.from_config(
        secure(cert, key, server_certificate=str(pairs["server"][0]), trusted=str(tmp_path))
    )
    assert settings.secure and settings.certificate == str(cert)
    Security.from_config({**secure(cert, key), "mode": "Sign"})


@pytest.mark.parametrize(
    ("has_certificate", "has_key"), [(False, True), (True, False), (False, False)]
)
def test_a_secure_policy_without_its_files_names_them_and_the_command(
    pairs, has_certificate, has_key
):
    cert, key = pairs["a"]
    node = secure(cert if has_certificate else None, key if has_key else None)
    with pytest.raises(OpcUaSettingsError) as error:
        Security.from_config(node)
    message = str(error.value)
    assert "security.certificate" in message and "security.private_key" in message
    assert "procrl-certificate" in message and "security=none" in message


def test_a_certificate_with_another_keys_private_key_is_refused_naming_both(pairs):
    cert, _ = pairs["a"]
    _, other_key = pairs["b"]
    with pytest.raises(OpcUaSettingsError) as error:
        Security.from_config(secure(cert, other_key))
    message = str(error.value)
    assert f"security.private_key={other_key}" in message
    assert f"security.certificate={cert}" in message and "is not the key of" in message


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("certificate", "security.certificate={path}: cannot be read"),
        ("private_key", "security.private_key={path}: cannot be read"),
        ("server_certificate", "security.server_certificate={path}: cannot be read"),
        ("trusted", "security.trusted={path}: no such folder or file"),
    ],
)
def test_a_missing_file_is_named(pairs, tmp_path, setting, message):
    cert, key = pairs["a"]
    path = tmp_path / "nope.der"
    node = {**secure(cert, key), setting: str(path)}
    with pytest.raises(OpcUaSettingsError, match=re.escape(message.format(path=path))):
        Security.from_config(node)


def test_files_of_the_wrong_kind_are_named(pairs, tmp_path):
    cert, key = pairs["a"]
    junk = tmp_path / "junk"
    junk.write_bytes(b"not a certificate")
    with pytest.raises(OpcUaSettingsError, match=f"security.certificate={junk} is not a cert"):
        Security.from_config(secure(junk, key))
    with pytest.raises(OpcUaSettingsError, match=f"security.private_key={cert} is not an unenc"):
        Security.from_config(secure(cert, cert))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"policy": "Basic128Rsa15"}, "security.policy='Basic128Rsa15' is not one of none, "),
        ({"policy": "None"}, "security.policy='None' is not one of"),
        ({"mode": "Encrypt"}, "security.mode='Encrypt' is not one of Sign, SignAndEncrypt"),
    ],
)
def test_unknown_policy_and_mode_names_are_refused(change, message):
    with pytest.raises(OpcUaSettingsError, match=re.escape(message)):
        Security.from_config({**NONE, **change})


def test_an_unknown_setting_is_named_with_the_known_ones():
    with pytest.raises(OpcUaSettingsError, match=r"security\.passwrd is not a security setting"):
        Security.from_config({**NONE, "passwrd": "x"})


# --- credentials --------------------------------------------------------------------------


@pytest.fixture
def no_env(monkeypatch):
    monkeypatch.delenv(USER_ENV, raising=False)
    monkeypatch.delenv(PASSWORD_ENV, raising=False)
    return monkeypatch


@pytest.mark.parametrize(
    ("user", "password", "expected"),
    [
        ("bob", "s3cret", ("bob", "s3cret")),
        ("bob", None, ("bob", "")),
        (None, None, None),
        ("", None, None),
    ],
)
def test_credentials_come_from_the_environment(no_env, user, password, expected):
    if user is not None:
        no_env.setenv(USER_ENV, user)
    if password is not None:
        no_env.setenv(PASSWORD_ENV, password)
    assert credentials(Security(**NONE)) == expected


def test_a_password_without_a_user_is_refused(no_env):
    no_env.setenv(PASSWORD_ENV, "s3cret")
    with pytest.raises(OpcUaSettingsError, match=f"{PASSWORD_ENV} is set but {USER_ENV} is not"):
        credentials(Security(**NONE))


def write_credentials(path: Path, text: str, mode: int) -> Security:
    path.write_text(text)
    path.chmod(mode)
    return Security(**NONE, credentials_file=str(path))


def test_a_credentials_file_for_the_owner_only_is_read_without_a_warning(no_env, tmp_path):
    no_env.setenv(USER_ENV, "from-env")
    settings = write_credentials(tmp_path / "cred", "  alice \n pass word \nignored\n", 0o600)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the file wins over the environment; the user is stripped, the password is not
        assert credentials(settings) == ("alice", " pass word ")


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o660, 0o644])
def test_a_credentials_file_others_can_read_gives_a_warning(no_env, tmp_path, mode):
    path = tmp_path / "cred"
    settings = write_credentials(path, "alice\npw\n", mode)
    with pytest.warns(UserWarning, match=re.escape(f"chmod 600 {path}")):
        assert credentials(settings) == ("alice", "pw")


@pytest.mark.parametrize("text", ["alice\n", "", "\npw\n", "   \npw\n"])
def test_a_credentials_file_without_user_and_password_lines_is_refused(no_env, tmp_path, text):
    settings = write_credentials(tmp_path / "cred", text, 0o600)
    with pytest.raises(OpcUaSettingsError, match="user name on its first line and the password"):
        credentials(settings)


def test_a_missing_credentials_file_is_named(no_env, tmp_path):
    path = tmp_path / "nope"
    with pytest.raises(OpcUaSettingsError, match=re.escape(f"credentials_file={path}: cannot")):
        credentials(Security(**NONE, credentials_file=str(path)))


@pytest.mark.parametrize(
    ("given", "expected", "same"),
    [
        ("pw", "pw", True),
        ("pw", "pW", False),
        ("", "pw", False),
        (None, "pw", False),
        ("", "", True),
        ("pässwört", "pässwört", True),
    ],
)
def test_same_secret_compares_passwords(given, expected, same):
    assert same_secret(given, expected) is same


# --- secrets on the command line ----------------------------------------------------------


@pytest.mark.parametrize(
    ("arg", "key"),
    [
        ("+security.password=x", "security.password"),
        ("security.password=x", "security.password"),
        ("security.user=bob", "security.user"),
        ("++security.username=bob", "security.username"),
        ("~security.password", "security.password"),
        ("security.Password=x", "security.password"),
    ],
)
def test_user_names_and_passwords_on_the_command_line_are_refused(arg, key):
    message = refuse_secrets_on_command_line(["run=x", arg])
    assert message is not None and message.startswith(f"{key}: ")
    assert PASSWORD_ENV in message and USER_ENV in message
    assert "security.credentials_file" in message


@pytest.mark.parametrize(
    "args",
    [
        [],
        ["run=outputs/x", "security=none", "endpoint=opc.tcp://h:4840/"],
        ["security.credentials_file=/etc/procrl/cred", "period=0.5"],
        ["nodes.y=ns=2;s=user"],
    ],
)
def test_ordinary_overrides_pass(args):
    assert refuse_secrets_on_command_line(args) is None


# --- node ids -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("ns=2;s=y", ["ns=2;s=y"]),
        ("ns=2;i=1001", ["ns=2;i=1001"]),
        (["ns=2;s=y1", "ns=2;s=y2"], ["ns=2;s=y1", "ns=2;s=y2"]),
        (("ns=3;s=a",), ["ns=3;s=a"]),
    ],
)
def test_node_ids_accept_one_id_or_a_list(value, expected):
    assert node_ids("y", value) == expected


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("ns=2;x=y", "nodes.y='ns=2;x=y' is not an OPC UA node id"),
        (["ns=2;s=a", "ns=x;s=b"], "nodes.y='ns=x;s=b' is not an OPC UA node id"),
        ([], "nodes.y is empty"),
        ([1001], "nodes.y=1001 is not a node id: write it as a string"),
        (["ns=2;s=a", None], "nodes.y=None is not a node id"),
    ],
)
def test_malformed_node_ids_are_refused_naming_the_key(value, message):
    with pytest.raises(OpcUaSettingsError, match=re.escape(message)):
        node_ids("y", value)


# --- python -m procrl.certificate -------------------------------------------------------------


def certificate(monkeypatch, *args: str) -> int:
    """``python -m procrl.certificate <args>`` in this process; its exit status."""
    monkeypatch.setattr(sys, "argv", ["procrl.certificate", *args])
    try:
        cli()
    except SystemExit as stopped:
        return stopped.code
    return 0


def test_the_certificate_command_writes_a_pair(tmp_path, capsys, monkeypatch):
    stem = tmp_path / "deep" / "plant"
    assert certificate(monkeypatch, f"out={stem}", "role=server", "days=30") == 0
    cert, key = stem.with_suffix(".der"), stem.with_suffix(".pem")
    assert cert.is_file() and stat.S_IMODE(key.stat().st_mode) == 0o600
    assert uri_of(cert) == f"urn:{HOST}:procrl:plant_server"  # the server's default
    out = capsys.readouterr()
    assert out.err == ""
    assert out.out.startswith(f"written: {cert} (SHA-256 {fingerprint(cert.read_bytes())})")
    Security.from_config(secure(cert, key))  # a pair that passes the check


def test_the_certificate_command_names_a_client_serve_by_default(tmp_path, monkeypatch):
    assert certificate(monkeypatch, f"out={tmp_path / 'c'}") == 0
    assert uri_of(tmp_path / "c.der") == f"urn:{HOST}:procrl:serve"
    assert certificate(monkeypatch, f"out={tmp_path / 'n'}", "name=bench") == 0
    assert uri_of(tmp_path / "n.der") == f"urn:{HOST}:procrl:bench"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "out=<stem> is required"),
        (["role=server"], "out=<stem> is required"),
        (["out="], "out=<stem> is required"),
        (["out=OUT", "colour=red"], "'colour' is not a key of the config"),
        (["out=OUT", "role=foo"], "role='foo' must be client or server"),
        (["out=OUT", "days=0"], "days=0 must be a whole number >= 1"),
        (["out=OUT", "days=ten"], "days='ten' must be a whole number >= 1"),
        (["out=OUT", "days=2.5"], "days=2.5 must be a whole number >= 1"),
        (["out=TMP/file/x"], "cannot write"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_naming_them(
    tmp_path, capsys, monkeypatch, args, message
):
    (tmp_path / "file").write_text("a file, not a folder")
    args = [a.replace("OUT", str(tmp_path / "c")).replace("TMP", str(tmp_path)) for a in args]
    assert certificate(monkeypatch, *args) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.startswith("procrl-certificate: ")
    assert out.err.count("\n") == 1 and message in out.err, out.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
