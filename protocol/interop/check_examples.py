# Independent check of PROTOCOL.md §8 with another Noise implementation:
#   pip install noiseprotocol && python3 protocol/interop/check_examples.py
# Uses only what PROTOCOL.md states (fixed keys, prologue, framing, seq as nonce).
import hashlib
import os
import re
import struct
from noise.connection import NoiseConnection, Keypair
doc = open(os.path.join(os.path.dirname(__file__), '..', 'PROTOCOL.md')).read()
def ex(name):
    m = re.search(r'<!-- example: %s -->\n```text\n(.*?)```' % re.escape(name), doc, re.S)
    return bytes(int(h, 16) for h in m.group(1).split())
keys = ex('public-keys'); leader_pub = keys[:32]
hello_f, hello_l = ex('hello')[4:], ex('leader-hello')[4:]
prologue = b'teleop/6' + hello_f + hello_l
assert prologue == ex('prologue')
i = NoiseConnection.from_name(b'Noise_IK_25519_ChaChaPoly_BLAKE2s')
i.set_as_initiator()
i.set_keypair_from_private_bytes(Keypair.STATIC, bytes([0x46]*32))
i.set_keypair_from_public_bytes(Keypair.REMOTE_STATIC, leader_pub)
i.set_keypair_from_private_bytes(Keypair.EPHEMERAL, bytes([0xE1]*32))
i.set_prologue(prologue)
i.start_handshake()
m1 = i.write_message()
assert len(m1) == 96
assert ex('noise-1') == (98).to_bytes(4,'little') + bytes([1, 96]) + m1, "noise-1"
r = NoiseConnection.from_name(b'Noise_IK_25519_ChaChaPoly_BLAKE2s')
r.set_as_responder()
r.set_keypair_from_private_bytes(Keypair.STATIC, bytes([0x4C]*32))
r.set_keypair_from_private_bytes(Keypair.EPHEMERAL, bytes([0xE2]*32))
r.set_prologue(prologue)
r.start_handshake()
r.read_message(m1)
m2 = r.write_message()
assert ex('noise-2') == (50).to_bytes(4,'little') + bytes([1, 48]) + m2, "noise-2"
i.read_message(m2)
def seal(conn, seq, plain):
    cs = conn.noise_protocol.cipher_state_encrypt
    cs.n = seq
    ct = conn.encrypt(plain)
    p = seq.to_bytes(8, 'little') + ct
    return len(p).to_bytes(4, 'little') + p
assert ex('identity-request') == seal(r, 1, bytes([2])), "identity-request"
assert ex('identity') == seal(i, 1, bytes([3, 5]) + b'arm-1'), "identity"
# §3.5: the canonical encoding of the example's parameters, from the values
# §8 states and the encoding rules of §2, and its SHA-256.
def varint(n):
    out = b''
    while True:
        b, n = n & 0x7F, n >> 7
        out += bytes([b | (0x80 if n else 0)])
        if not n:
            return out
def f64s(values):
    return b''.join(struct.pack('<d', v) for v in values)
canonical = (varint(1000) + bytes([3]) + varint(20)
             + f64s([0.02] * 3 + [0.06] * 3 + [0.8] * 3 + [0.5] * 3)
             + bytes([0]) + f64s([100.0] * 3 + [10.0] * 3 + [10.0] * 3)
             + bytes([0]) + bytes([0]))  # transport 0, system 0
assert ex('parameters-canonical') == canonical, "parameters-canonical"
assert ex('parameters-digest') == hashlib.sha256(canonical).digest(), "parameters-digest"
# §2 and §2.1: the leader state of §8 from its stated values, then sealed
# as the leader's frame 5 (leader → follower is the responder's sending key).
state = (bytes([8]) + varint(1000) + varint(900) + varint(40)
         + f64s([0.5, 0.0, 0.25] + [0.0] * 3 + [1.5, 0.0, 0.0]) + bytes([1, 1])
         + varint(5) + f64s([0.0] * 3 + [0.25, 0.0, 0.0] + [0.0] * 3 + [0.125]
                            + [0.0] * 6) + bytes([0, 0, 0]))
assert len(state) == 212 and ex('leader-state-plaintext') == state, "leader-state-plaintext"
assert ex('sealed-leader-state') == seal(r, 5, state), "sealed-leader-state"
# §9: the same state as the leader's first datagram of a UDP session: the
# nonce 2^63 + 1, no length prefix (the handshake gives the same keys).
def seal_datagram(conn, nonce, plain):
    cs = conn.noise_protocol.cipher_state_encrypt
    cs.n = nonce
    return nonce.to_bytes(8, 'little') + conn.encrypt(plain)
assert ex('datagram-leader-state') == seal_datagram(r, 2**63 + 1, state), "datagram-leader-state"
print("PROTOCOL.md §8 reproduced by python noiseprotocol: public keys, prologue, noise-1, noise-2, identity-request, identity, parameters-canonical, parameters-digest, leader-state-plaintext, sealed-leader-state, datagram-leader-state")
