"""observations: ``unit`` is the SI unit of ``value``; the value and unit as sent are kept in
``sent_value`` and ``sent_unit``

Before this revision ``unit`` held the unit the value was sent in beside the SI value (55 cm
read back as "0.55 cm"). Existing rows: ``sent_unit`` takes the old ``unit``, ``sent_value`` is
recomputed from the SI value with that unit's factor, and ``unit`` becomes the quantity's SI
unit. The factors are spelled out here as they were at this revision (solver.formats.UNITS).

Revision ID: 0007
Revises: 0006
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

#: quantity -> (SI unit, {unit as stored before 0006: factor to SI})
UNITS: dict[str, tuple[str, dict[str, float]]] = {
    "depth": ("m", {"m": 1.0, "cm": 0.01, "mm": 0.001}),
    "volume": ("m3", {"m3": 1.0, "m^3": 1.0, "m³": 1.0, "l": 0.001}),
    "flow": ("m3/s", {"m3/s": 1.0, "m^3/s": 1.0, "m³/s": 1.0, "l/s": 0.001}),
    "rain": ("mm/h", {"mm/h": 1.0, "mm/hr": 1.0}),
}


def upgrade() -> None:
    with op.batch_alter_table("observations", schema=None) as batch_op:
        batch_op.add_column(sa.Column("sent_value", sa.Double(), nullable=True))
        batch_op.add_column(
            sa.Column("sent_unit", sa.String(length=16), server_default="", nullable=False)
        )
    obs = sa.table(
        "observations",
        sa.column("quantity", sa.String),
        sa.column("value", sa.Double),
        sa.column("unit", sa.String),
        sa.column("sent_value", sa.Double),
        sa.column("sent_unit", sa.String),
    )
    for quantity, (si, factors) in UNITS.items():
        for unit, factor in factors.items():
            op.execute(
                obs.update()
                .where(obs.c.quantity == quantity, obs.c.unit == unit)
                .values(sent_unit=unit, sent_value=obs.c.value / factor)
            )
        op.execute(obs.update().where(obs.c.quantity == quantity).values(unit=si))


def downgrade() -> None:
    obs = sa.table("observations", sa.column("unit", sa.String), sa.column("sent_unit", sa.String))
    op.execute(obs.update().where(obs.c.sent_unit != "").values(unit=obs.c.sent_unit))
    with op.batch_alter_table("observations", schema=None) as batch_op:
        batch_op.drop_column("sent_unit")
        batch_op.drop_column("sent_value")
