import textwrap

import pytest

from tests.eval_protocols.protocol_helpers import TINY


@pytest.fixture
def write_protocol(tmp_path):
    """write(text=TINY, name="protocol.yaml"): the protocol text written under tmp_path; its path."""

    def write(text=TINY, name="protocol.yaml"):
        path = tmp_path / name
        path.write_text(textwrap.dedent(text))
        return path

    return write
