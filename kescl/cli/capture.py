"""Capture commands: capture, ogm-sim, import-csv, export-csv."""

from __future__ import annotations

import signal
import sys

import click

from kescl.capture.device import MAX_SPEEDUP, SimOptions
from kescl.capture.fabric import FABRICS
from kescl.cli.base import force_option, main


def _sim_options(prefix: str):
    """The virtual OGM's options, shared by `ogm-sim` and `capture --port sim` (under --sim-*)."""
    def opt(name, **kw):
        return click.option(f"--{prefix}{name}", f"{prefix.replace('-', '_')}{name.replace('-', '_')}", **kw)

    options = [
        opt("fabric", type=click.Choice(sorted(FABRICS)), default="satin", show_default=True,
            help="Which virtual fabric sits on the stage."),
        opt("seed", type=int, default=0, show_default=True,
            help="Seeds the camera noise, the link faults and the power-up axis positions."),
        opt("noise", type=click.FloatRange(min=0), default=1.0, show_default=True,
            help="Scale of the camera's shot and read noise (0: exact readings)."),
        opt("fault-rate", type=click.FloatRange(0, 1, max_open=True), default=0.0, show_default=True,
            help="Share of replies dropped or garbled (half each), e.g. 0.05."),
        opt("speedup", type=click.FloatRange(1, MAX_SPEEDUP), default=SimOptions.speedup,
            show_default=True, help=f"Divides motion, settling and exposure times ({MAX_SPEEDUP:g} is "
                                    f"the fastest)."),
    ]

    def decorate(f):
        for o in reversed(options):
            f = o(f)
        return f
    return decorate


def _sim(kw: dict, prefix: str):
    p = prefix.replace("-", "_")
    return SimOptions(fabric=kw[f"{p}fabric"], seed=kw[f"{p}seed"], noise=kw[f"{p}noise"],
                      fault_rate=kw[f"{p}fault_rate"], speedup=kw[f"{p}speedup"])


@main.command("capture")
@click.option("--port", help="Serial port of the OGM (a device path, a pty, or a pyserial URL such as "
                             "socket://HOST:PORT), or `sim` to start the built-in virtual OGM.")
@click.option("--plan", help="`specular` (the seed's Step 1, 116 samples), `specular-plus` (those and 84 "
                             "poses chosen to pin eta, masking, diffuse colour and the four-leaf "
                             "correction), `full` (Step 2) or a plan file (one 'theta_i phi_i theta_o phi_o' line per pose, degrees).")
@click.option("--reduced", is_flag=True, help="With --plan full: 15 degree stage and 6 degree camera "
                                              "steps (5,392 samples instead of 33,424).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Capture file to write (NAME.capture).")
@click.option("--resume", "resume_name", type=click.Path(dir_okay=False), metavar="NAME",
              help="Continue the capture NAME from its journal (NAME.journal); the plan, port and "
                   "virtual-OGM options come from the journal, --port overrides the port.")
@click.option("--timeout", type=click.FloatRange(min=0.01), default=1.0, show_default=True,
              help="Seconds to wait for each reply (READ adds its exposure).")
@click.option("--retries", type=click.IntRange(0, 100), default=5, show_default=True,
              help="Resends of a command whose reply timed out or came back garbled.")
@force_option
@_sim_options("sim-")
def capture_cmd(port, plan, reduced, output, resume_name, timeout, retries, force, **sim_kw):
    """Drive an OGM gonioreflectometer through a measurement plan into a capture file.

    The poses are ordered to keep axis travel short; each sample's exposure is
    bracketed until no stored reading is saturated; values are calibrated
    against the white reference plate and stored in 1/sr next to the raw
    readings. Every sample is journalled and fsynced (NAME.journal) before the
    next move, so a run stopped in any way continues with `--resume NAME`.

    \b
    Examples:
      kescl capture --port sim --plan specular -o satin.capture
      kescl capture --port /dev/ttyUSB0 --plan full -o satin-full.capture
      kescl capture --resume satin-full.capture
    """
    from kescl.capture.runner import run_capture
    from kescl.errors import KesclError

    if resume_name:
        ctx = click.get_current_context()
        given = [f"--{n.replace('_', '-')}" for n in ("plan", "output", "reduced", *sim_kw)
                 if ctx.get_parameter_source(n) != click.core.ParameterSource.DEFAULT]
        if given:
            raise KesclError("--resume takes the plan, output and virtual-OGM options from the journal; "
                             "drop " + ", ".join(given) + ".")
        name = resume_name[:-len(".journal")] if resume_name.endswith(".journal") else resume_name
        target, resume = name, True
    else:
        if not (port and plan and output):
            raise KesclError("a new capture needs --port, --plan and -o NAME.capture "
                             "(or --resume NAME to continue one).")
        target, resume = output, False
    sim = _sim(sim_kw, "sim-") if port == "sim" and not resume else None
    echo = lambda msg: click.echo(f"kescl capture: {msg}", err=True)  # noqa: E731
    def interrupt(*_):
        raise KeyboardInterrupt               # SIGTERM stops as cleanly as Ctrl-C, with the same hint

    signal.signal(signal.SIGTERM, interrupt)
    try:
        cap = run_capture(target, plan, port, resume=resume, reduced=reduced, sim=sim, timeout=timeout,
                          retries=retries, force=force, echo=echo)
    except KeyboardInterrupt:
        from kescl.capture.journal import journal_path

        if journal_path(target).exists():
            echo(f"interrupted; every sample so far is in the journal: `kescl capture --resume {target}` "
                 f"continues.")
        else:                                 # stopped while connecting: no journal, nothing to resume
            echo("interrupted before the first sample; nothing was written, so run the same command "
                 "again to start.")
        sys.exit(130)
    echo(f"wrote {target}: {cap.n} samples in {cap.meta['duration_s']:.1f} s of capturing")


@main.command("ogm-sim")
@click.option("--tcp", "tcp_port", type=click.IntRange(0, 65535), default=None,
              help="Serve on this TCP port (0: any free one) for socket://HOST:PORT instead of a pty.")
@click.option("--host", default="127.0.0.1", show_default=True, help="Address for --tcp.")
@_sim_options("")
def ogm_sim(tcp_port, host, **sim_kw):
    """Run a virtual OGM that speaks the OGM protocol (formats/ogm-protocol.md).

    It prints the port to connect to (a pseudo-terminal path, or a socket://
    URL with --tcp) on stdout and serves until interrupted. The fabric on its
    stage is a fibre-based microfacet satin (kescl.capture.fabric), not
    kescl's KES model, so fitting its captures is a real test. It homes,
    travels, settles, exposes and saturates like hardware, with time divided
    by the speed-up factor, and drops or garbles the given share of replies.

    \b
    Example:
      kescl ogm-sim --speedup 1000 &        # prints e.g. /dev/pts/7
      kescl capture --port /dev/pts/7 --plan specular -o s.capture
    """
    from kescl.capture.device import PtyServer, TcpServer, VirtualOGM

    options = _sim(sim_kw, "")
    device = VirtualOGM(options)
    server = PtyServer(device) if tcp_port is None else TcpServer(device, host, tcp_port)
    click.echo(server.path if tcp_port is None else server.url)
    sys.stdout.flush()
    click.echo(f"kescl ogm-sim: virtual OGM ({', '.join(f'{k}={v}' for k, v in options.to_dict().items())}) "
               f"ready; stop it with Ctrl-C.", err=True)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()


@main.command("import-csv")
@click.argument("csv_file", type=click.Path(exists=True, dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Capture file to write (NAME.capture).")
@force_option
def import_csv_cmd(csv_file, output, force):
    """Turn a plain CSV of calibrated BRDF samples into a capture file.

    Columns (header line required, any order, extra columns ignored):
    theta_i, phi_i, theta_o, phi_o in degrees (fabric frame: x weft, y warp)
    and either `value` or `r`, `g`, `b`, as BRDF in 1/sr. Rows with missing
    or non-numeric cells, NaN, negative values or angles outside theta in
    [0, 90] and phi in [-360, 360] are refused with their line number.
    """
    from kescl.capture.file import import_csv
    from kescl.fileio import check_outputs

    check_outputs([output], [csv_file], force=force)
    cap = import_csv(csv_file, output)
    click.echo(f"kescl import-csv: wrote {output}: {cap.n} samples", err=True)


@main.command("export-csv")
@click.argument("capture_file", type=click.Path(exists=True, dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="CSV file to write.")
@force_option
def export_csv_cmd(capture_file, output, force):
    """Write a capture's geometry and calibrated BRDF (1/sr) as a plain CSV.

    Columns: theta_i, phi_i, theta_o, phi_o (degrees) and r, g, b (or value
    for an achromatic capture): the same layout import-csv reads.
    """
    from kescl.capture.file import export_csv
    from kescl.fileio import check_outputs

    check_outputs([output], [capture_file], force=force)
    cap = export_csv(capture_file, output)
    click.echo(f"kescl export-csv: wrote {output}: {cap.n} samples", err=True)
