"""A TCP relay that delays every byte by a fixed time in both directions (for the several-hosts tests).

The kernel here has no ``netem`` qdisc, so the delay of a link is added by relaying its TCP stream:
each chunk read from one side is written to the other ``delay`` seconds after it was read, in order,
so the stream's content and order are untouched and only its timing changes.

    python tests/relay.py LISTEN_HOST:PORT TARGET_HOST:PORT DELAY_S

It prints ``listening`` once it accepts connections, and runs until killed.
"""

from __future__ import annotations

import asyncio
import sys


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, delay_s: float) -> None:
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

    async def send() -> None:
        while True:
            due, chunk = await queue.get()
            if not chunk:
                break
            await asyncio.sleep(max(0.0, due - loop.time()))
            writer.write(chunk)
            await writer.drain()
        writer.close()

    sender = asyncio.create_task(send())
    try:
        while chunk := await reader.read(65536):
            queue.put_nowait((loop.time() + delay_s, chunk))
    finally:
        queue.put_nowait((0.0, b""))
        await sender


async def main(listen: str, target: str, delay_s: float) -> None:
    (lhost, lport), (thost, tport) = (a.rsplit(":", 1) for a in (listen, target))

    async def on_client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        up_reader, up_writer = await asyncio.open_connection(thost, int(tport))
        await asyncio.gather(_pipe(reader, up_writer, delay_s), _pipe(up_reader, writer, delay_s),
                             return_exceptions=True)

    server = await asyncio.start_server(on_client, lhost, int(lport))
    print("listening", flush=True)
    async with server:
        await server.serve_forever()


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], float(sys.argv[3])))
