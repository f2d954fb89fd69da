"""An independent reference of quartet's end-to-end protection, written from the DBC comments
(not from our Rust code): CRC-8/SAE-J1850 bit by bit, and the CRC placement."""

def crc8_sae_j1850(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def crc_byte_of(message) -> int:
    """Byte index of the Crc signal of a cantools message."""
    sig = message.get_signal_by_name("Crc")
    assert sig.length == 8 and sig.start % 8 == 0 and sig.byte_order == "little_endian"
    return sig.start // 8


def frame_crc(frame_id: int, data: bytes, crc_byte: int) -> int:
    payload = bytes(data[:crc_byte]) + bytes(data[crc_byte + 1:])
    return crc8_sae_j1850(bytes([frame_id & 0xFF, frame_id >> 8]) + payload)


assert crc8_sae_j1850(b"123456789") == 0x4B, "catalogue check value of CRC-8/SAE-J1850"
