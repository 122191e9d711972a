"""Zenoh TLS, user/password authentication and access control: of every ``fleet run``, and of a run
on several hosts.

``fleet run`` makes a run's files itself, in the user's runtime folder (:func:`for_run`), unless
given ``--insecure``; ``fleet secure`` writes them where a user copies them to other hosts.

With a ``tls/HOST:PORT`` endpoint the files also encrypt every link: a new certificate authority
signs the router's certificate for HOST (its name or address), the router's configuration carries
its certificate and key, and every client's carries the authority's certificate, each inline
(base64), so that one file is all a host needs. The authority's private key is not kept: a new
``fleet secure`` makes a new set.

The world's session is the Zenoh router and every agent and tool is its client, so every message
between processes crosses the router: that is where an identity is checked (``transport/auth/usrpwd``)
and where each message is allowed or dropped (``access_control``, default "deny"). This module turns
a scenario and a run id into the router's configuration and one client configuration per vessel
(``vessel-<id>``) and for a read-only ``observer``, so that a vessel can publish only its own keys.
Everything here is pure — dicts and file contents — except :func:`write_configs`.

What zenoh 1.10 does with these rules (checked by tests/test_security.py and by hand):

- Rules act on the router's links to *other* processes, never on its own session: the world
  publishes observations and records everything without a rule of its own. A vessel may receive a
  message only through an ``egress`` rule on its link, and its own messages enter only through
  ``ingress`` rules.
- A client's declared publisher (the agents declare one per key) puts nothing on the wire until
  the router has told it of a matching subscriber, and that ``declare_subscriber`` is itself an
  egress message under the rules, checked with the subscriber's own key expression (the world's
  recorder: ``fleet/<run>/**``). Denied, the agent's commands vanish in its own process.
- ``key_exprs`` match by inclusion: a declaration wider than what a rule allows (a vessel
  subscribing to ``fleet/<run>/**``, a put on ``usv/*/cmd``) is dropped, not narrowed.
- Liveliness: an agent's token needs ``liveliness_token`` (ingress). A liveliness subscriber needs
  ``declare_liveliness_subscriber`` (ingress) and a liveliness query ``liveliness_query`` (ingress);
  both are answered with ``liveliness_token`` messages (egress), not ``reply``.
- Queries (``fleet ps``): the asker needs ``query`` (ingress) and ``reply`` (egress); an agent's
  queryable needs ``declare_queryable`` and ``reply`` (ingress) on its own key, and the query reaches
  it through ``query`` (egress) on a rule that includes the asked expression (``fleet/<run>/ps/**``).
- A wrong password, an unknown user or no credentials at all: the router closes the link during
  the handshake, so a client's ``zenoh.open`` fails.
- ``dictionary_file`` is resolved against the router's working directory, not the config file's,
  so it is written as an absolute path.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from fleet.net import discovery
from fleet.net.transport import DEFAULT_ENDPOINT
from fleet.protocol import KEY_TABLE, Keys
from fleet.scenario import Scenario

WORLD_USER = "world"
OBSERVER_USER = "observer"
ROUTER_FILE = "world.json5"
USERS_FILE = "users.txt"
ENDPOINT = re.compile(r"^(?P<proto>tcp|tls)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(?P<port>[0-9]{1,5})$")
CA_FILE = "ca.pem"  # the authority's certificate, for other tools; the configurations carry it inline
CERTIFICATE_DAYS = 365

Flow = Literal["ingress", "egress"]  # as seen by the router: from the client / towards the client
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")


@dataclass(frozen=True)
class Grant:
    """One allow rule: ``messages`` of ``user`` on ``key_exprs``, in the directions ``flows``."""

    user: str
    name: str
    flows: tuple[Flow, ...]
    messages: tuple[str, ...]
    key_exprs: tuple[str, ...]

    @property
    def rule_id(self) -> str:
        return f"{self.user}/{self.name}"


def vessel_user(vessel: str) -> str:
    return f"vessel-{vessel}"


def client_file(user: str) -> str:
    """File name of a client configuration, e.g. ``vessel-A.json5``."""
    return f"{user}.json5"


def users(scenario: Scenario) -> list[str]:
    return [WORLD_USER, *(vessel_user(v) for v in scenario.ids), OBSERVER_USER]


def new_passwords(scenario: Scenario) -> dict[str, str]:
    """A fresh random password per user (URL-safe, so never a ':' that would break the dictionary)."""
    return {u: secrets.token_urlsafe(24) for u in users(scenario)}


def check_endpoint(endpoint: str) -> str:
    """``tcp/HOST:PORT``, ``tls/HOST:PORT`` or ValueError (zenoh's own parser accepts port 99999)."""
    m = ENDPOINT.match(endpoint)
    if m is None or not 0 < int(m["port"]) < 65536:
        raise ValueError(f"endpoint {endpoint!r}: expected tcp/HOST:PORT or tls/HOST:PORT, "
                         "e.g. tls/192.168.1.10:7447")
    return endpoint


@dataclass(frozen=True)
class TlsMaterial:
    """PEM texts: the authority's certificate, and the router's certificate and private key."""

    ca_pem: bytes
    router_cert_pem: bytes
    router_key_pem: bytes


def new_tls(host: str) -> TlsMaterial:
    """A new authority (EC P-256) and a router certificate for ``host`` (a DNS name or an address)."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    valid = (now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=CERTIFICATE_DAYS))

    def certificate(subject: str, issuer: x509.Name, key, signer, extensions) -> x509.Certificate:
        builder = (x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
                   .issuer_name(issuer).public_key(key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(valid[0]).not_valid_after(valid[1]))
        for ext, critical in extensions:
            builder = builder.add_extension(ext, critical=critical)
        return builder.sign(signer, hashes.SHA256())

    ca_key, router_key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "usv-fleet run authority")])
    ca = certificate("usv-fleet run authority", ca_name, ca_key, ca_key, [
        (x509.BasicConstraints(ca=True, path_length=0), True),
        (x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                       key_encipherment=False, data_encipherment=False, key_agreement=False,
                       encipher_only=False, decipher_only=False), True)])
    bare = host.strip("[]")
    try:
        san = x509.IPAddress(ipaddress.ip_address(bare))
    except ValueError:
        san = x509.DNSName(bare)
    router = certificate(WORLD_USER, ca_name, router_key, ca_key, [
        (x509.SubjectAlternativeName([san]), False),
        (x509.BasicConstraints(ca=False, path_length=None), True),
        (x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), False)])
    pem = serialization.Encoding.PEM
    return TlsMaterial(ca.public_bytes(pem), router.public_bytes(pem),
                       router_key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))


def _b64(pem: bytes) -> str:
    import base64

    return base64.b64encode(pem).decode()


def grants(scenario: Scenario, run: str) -> list[Grant]:
    """What each user may do on the run's keys; everything else is denied. A vessel's rights are
    the key table's (:data:`fleet.protocol.KEY_TABLE`): what its agent speaks, on its own keys, and
    what an agent reads."""
    k = Keys(run)

    def agent_keys(v: str, what: str, *, speaks: bool) -> tuple[str, ...]:
        return tuple(k.of(c, v if c.per_vessel else None) for c in KEY_TABLE if c.what == what and (
            c.speaker == "agent" if speaks else "agent" in c.readers and c.speaker == "world"))

    out = [Grant(WORLD_USER, "all", ("ingress", "egress"), ALL_MESSAGES, (k.all,))]
    for v in scenario.ids:
        u = vessel_user(v)
        heard = agent_keys(v, "message", speaks=False)
        watched = agent_keys(v, "token", speaks=False)
        out += [
            Grant(u, "publish", ("ingress",), ("put",), agent_keys(v, "message", speaks=True)),
            # its token, naming its session (alive/usv/<id>/<zid>) or not
            Grant(u, "alive", ("ingress",), ("liveliness_token",),
                  tuple(e for key in agent_keys(v, "token", speaks=True) for e in (key, f"{key}/*"))),
            # The agent lives as long as the world: it watches the world's liveliness token.
            Grant(u, "watch-world", ("ingress",), ("declare_liveliness_subscriber", "liveliness_query"), watched),
            Grant(u, "world-alive", ("egress",), ("liveliness_token",), watched),
            Grant(u, "subscribe", ("ingress",), ("declare_subscriber",), heard),
            Grant(u, "receive", ("egress",), ("put",), heard),
            # A client's declared publisher sends only once it has heard of a matching subscriber,
            # and the world records through one subscriber on fleet/<run>/**: without this, the
            # agent's commands are dropped inside its own process. It reveals key names, no data.
            Grant(u, "hear-subscribers", ("egress",), ("declare_subscriber",), (k.all,)),
            # `fleet ps`: it answers on its own ps key the queries asked of every process's.
            Grant(u, "answer-ps", ("ingress",), ("declare_queryable", "reply"), agent_keys(v, "queryable", speaks=True)),
            Grant(u, "asked-ps", ("egress",), ("query",), (k.ps_all,)),
            # who the world is: the session an agent takes observations from
            Grant(u, "ask-world", ("ingress",), ("query",), (k.ps_world,)),
            Grant(u, "world-answers", ("egress",), ("reply",), (k.ps_world,)),
        ]
    out += [
        Grant(OBSERVER_USER, "subscribe", ("ingress",),
              ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"), (k.all,)),
        Grant(OBSERVER_USER, "receive", ("egress",), ("put", "liveliness_token"), (k.all,)),
        # `fleet ps`, and a viewer's question for the scenario
        Grant(OBSERVER_USER, "ask", ("ingress",), ("query",), (k.ps_all, k.scenario)),
        Grant(OBSERVER_USER, "answers", ("egress",), ("reply",), (k.ps_all, k.scenario)),
    ]
    return out


def access_control(scenario: Scenario, run: str) -> dict[str, Any]:
    """The router's ``access_control`` block: one subject per user, one policy per subject."""
    gs = grants(scenario, run)
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [{"id": g.rule_id, "permission": "allow", "flows": list(g.flows), "messages": list(g.messages),
                   "key_exprs": list(g.key_exprs)} for g in gs],
        "subjects": [{"id": u, "usernames": [u]} for u in users(scenario)],
        "policies": [{"id": u, "subjects": [u], "rules": [g.rule_id for g in gs if g.user == u]}
                     for u in users(scenario)],
    }


def router_config(scenario: Scenario, run: str, endpoint: str, passwords: dict[str, str],
                  dictionary_file: str, tls: TlsMaterial | None = None) -> dict[str, Any]:
    """The world's Zenoh configuration: a router listening on ``endpoint``, checking every client."""
    transport: dict[str, Any] = {"auth": {"usrpwd": {"user": WORLD_USER, "password": passwords[WORLD_USER],
                                                     "dictionary_file": dictionary_file}}}
    if tls is not None:
        transport["link"] = {"tls": {"listen_certificate_base64": _b64(tls.router_cert_pem),
                                     "listen_private_key_base64": _b64(tls.router_key_pem)}}
    return {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": transport,
        "access_control": access_control(scenario, run),
    }


def client_config(endpoint: str, user: str, password: str, tls: TlsMaterial | None = None) -> dict[str, Any]:
    """A client of the world's router, authenticated as ``user`` (and checking the router's certificate)."""
    transport: dict[str, Any] = {"auth": {"usrpwd": {"user": user, "password": password}}}
    if tls is not None:
        transport["link"] = {"tls": {"root_ca_certificate_base64": _b64(tls.ca_pem)}}
    return {
        "mode": "client",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": transport,
    }


def users_file(passwords: dict[str, str]) -> str:
    """The router's dictionary: one ``user:password`` a line."""
    return "".join(f"{u}:{p}\n" for u, p in passwords.items())


def config_files(scenario: Scenario, run: str, endpoint: str, passwords: dict[str, str],
                 dictionary_file: str, tls: TlsMaterial | None = None) -> dict[str, str]:
    """File name → contents of every file a secured run needs (JSON is valid JSON5)."""
    files = {USERS_FILE: users_file(passwords),
             ROUTER_FILE: _json(router_config(scenario, run, endpoint, passwords, dictionary_file, tls))}
    for u in users(scenario)[1:]:
        files[client_file(u)] = _json(client_config(endpoint, u, passwords[u], tls))
    if tls is not None:
        files[CA_FILE] = tls.ca_pem.decode()
    return files


def write_private(path: Path, text: str) -> Path:
    """Write a new file readable by its owner alone (mode 0600); FileExistsError if it is there."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return path


def router_address(endpoint: str) -> tuple[str, int]:
    """(host, port) of a ``tcp/HOST:PORT`` or ``tls/HOST:PORT`` endpoint (an IPv6 host without its brackets)."""
    m = ENDPOINT.match(check_endpoint(endpoint))
    return m["host"].strip("[]"), int(m["port"])


def write_configs(scenario: Scenario, run: str, out: Path, endpoint: str) -> dict[str, Path]:
    """Write every file into ``out`` (mode 0600, folder 0700) with fresh passwords; never overwrite.

    Raises FileExistsError naming the first file already there, before writing anything.
    """
    out = out.resolve()
    m = ENDPOINT.match(check_endpoint(endpoint))
    tls = new_tls(m["host"]) if m["proto"] == "tls" else None
    files = config_files(scenario, run, endpoint, new_passwords(scenario), str(out / USERS_FILE), tls)
    for name in files:
        if (out / name).exists():
            raise FileExistsError(f"{out / name} exists: choose another --out or remove the old files")
    out.mkdir(mode=0o700, parents=True, exist_ok=True)
    return {name: write_private(out / name, text) for name, text in files.items()}


@dataclass(frozen=True)
class RunCredentials:
    """A local run's files (:func:`for_run`): where each process finds its own."""

    folder: Path

    @classmethod
    def of(cls, run: str) -> "RunCredentials":
        """Where run ``run``'s are on this host (:func:`fleet.net.discovery.credentials_dir`)."""
        return cls(discovery.credentials_dir(run))

    @property
    def router(self) -> Path:
        return self.folder / ROUTER_FILE

    @property
    def users(self) -> Path:
        """The router's dictionary of users and passwords."""
        return self.folder / USERS_FILE

    @property
    def observer(self) -> Path:
        return self.folder / client_file(OBSERVER_USER)

    def vessel(self, vessel: str) -> Path:
        return self.folder / client_file(vessel_user(vessel))

    def remove(self) -> None:
        """Remove the files and their folder (what is already gone is no error)."""
        shutil.rmtree(self.folder, ignore_errors=True)


def observer_config(run: str) -> str | None:
    """The observer's Zenoh configuration of run ``run``, if ``fleet run`` secured it on this host."""
    path = RunCredentials.of(run).observer
    return str(path) if path.is_file() else None


def secured_run_at(endpoints: tuple[str, ...] | list[str]) -> discovery.RunRecord | None:
    """The live run on this host listening at one of ``endpoints`` whose router ``fleet run``
    secured, if any: why a client without credentials is refused there."""
    for record in discovery.live_runs():
        if set(record.connect_endpoints) & set(endpoints) and observer_config(record.run):
            return record
    return None


def for_run(scenario: Scenario, run: str, endpoint: str = DEFAULT_ENDPOINT) -> RunCredentials:
    """Fresh credentials and access control for ``run`` on this host, written into
    :func:`fleet.net.discovery.credentials_dir` (folder 0700, files 0600) and owned by this process;
    the endpoint in them is ``endpoint`` (the processes are told where the router really listens;
    a ``tls/HOST:PORT`` one makes the certificates for HOST, so every link of the run is encrypted).

    A folder left by a launcher that died is replaced; one of a launcher still running is a
    FileExistsError: that run id is in use.
    """
    folder = RunCredentials.of(run).folder
    owner = discovery.credentials_owner(folder)
    if owner is not None and owner != os.getpid() and discovery.pid_alive(owner):
        raise FileExistsError(f"run {run} is going on (its credentials are in {folder}): choose another --run")
    shutil.rmtree(folder, ignore_errors=True)
    discovery.runtime_dir().mkdir(mode=0o700, parents=True, exist_ok=True)
    write_configs(scenario, run, folder, endpoint)
    write_private(folder / discovery.OWNER_FILE, str(os.getpid()))
    return RunCredentials(folder)


def _json(config: dict[str, Any]) -> str:
    return json.dumps(config, indent=2) + "\n"
