"""every value an observation was sent with (observation_revisions), and what each control
step planned from (operation_steps.planned_from)

Existing observations get one revision: the value in force, numbered as their ``revised``
count (the values they replaced were not kept before this revision). Existing steps have no
``planned_from`` (NULL): they cannot be replayed.

Revision ID: 0008
Revises: 0007
"""

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "observation_revisions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("observation_id", sa.Integer(), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("value", sa.Double(), nullable=False),
        sa.Column("unit", sa.String(length=16), nullable=False),
        sa.Column("sent_value", sa.Double(), nullable=True),
        sa.Column("sent_unit", sa.String(length=16), nullable=False),
        sa.Column("arrived_at", sa.DateTime(), nullable=False),
        sa.Column("source", sa.String(length=255), nullable=False),
        sa.Column("sent_by", sa.String(length=255), server_default="", nullable=False),
        sa.ForeignKeyConstraint(["observation_id"], ["observations.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("observation_revisions", schema=None) as batch_op:
        batch_op.create_index(
            "ux_observation_revisions", ["observation_id", "revision"], unique=True
        )
    op.execute(
        "INSERT INTO observation_revisions (observation_id, revision, value, unit, sent_value, "
        "sent_unit, arrived_at, source, sent_by) SELECT id, revised, value, unit, sent_value, "
        "sent_unit, arrived_at, source, sent_by FROM observations ORDER BY id"
    )
    with op.batch_alter_table("operation_steps", schema=None) as batch_op:
        batch_op.add_column(sa.Column("planned_from", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("operation_steps", schema=None) as batch_op:
        batch_op.drop_column("planned_from")
    with op.batch_alter_table("observation_revisions", schema=None) as batch_op:
        batch_op.drop_index("ux_observation_revisions")
    op.drop_table("observation_revisions")
