<scene version="2.1.0">

<!-- tire-small: a small test copy of the mvpt scene suite's `tire` (see SOURCE.md for what
     was taken and changed).  The tire mesh and its material as in the original, its textures
     downsampled to 64x64; one of the four strings of fairy lights; a rectangle floor in place
     of the original floor mesh. -->

<!-- Defaults, these can be set via the command line: -Darg=value -->

	<default name="integrator" value="path"/>
	<default name="env_radiance" value="0.5"/>
	<default name="spp" value="16"/>
	<default name="resx" value="64"/>
	<default name="resy" value="64"/>
	<default name="max_depth" value="8" />
	<integrator type="$integrator">
		<integer name="max_depth" value="$max_depth" />
	</integrator>

<!-- Camera and Rendering Parameters (the original's camera) -->

	<sensor type="perspective">
		<string name="fov_axis" value="x"/>
		<float name="fov" value="39.597755"/>
		<float name="principal_point_offset_x" value="0.000000"/>
		<float name="principal_point_offset_y" value="-0.000000"/>
		<float name="near_clip" value="0.100000"/>
		<float name="far_clip" value="1000.000000"/>
		<transform name="to_world">
			<rotate x="1" angle="-158.39999621165458"/>
			<rotate y="1" angle="40.40001569530265"/>
			<rotate z="1" angle="179.999991348578"/>
			<translate value="-58.180054 78.764748 71.049805"/>
		</transform>
		<sampler type="independent">
			<integer name="sample_count" value="$spp"/>
		</sampler>
		<film type="hdrfilm">
			<integer name="width" value="$resx"/>
			<integer name="height" value="$resy"/>
			<!-- box, not Mitsuba's default gaussian: the tests on this scene use the box
			     filter's side estimators (unshared paths, the emitter control variate) -->
			<rfilter type="box"/>
		</film>
	</sensor>

<!-- Materials -->

	<!-- The floor: the original floor's principled parameters; its base colour, in place of
	     Floor_baseColor.png, the tire's downsampled base_color tiled 24 x 24 (50 units a tile). -->
	<bsdf type="twosided" id="mat-Floor">
		<bsdf type="principled">
			<texture type="bitmap" name="base_color">
				<string name="filename" value="textures/base_color.png"/>
				<transform name="to_uv">
					<scale x="24" y="24"/>
				</transform>
			</texture>
			<float name="spec_tint" value="0.000000"/>
			<float name="spec_trans" value="0.000000"/>
			<float name="metallic" value="0.745455"/>
			<float name="anisotropic" value="0.000000"/>
			<float name="roughness" value="0.500000"/>
			<float name="sheen" value="0.000000"/>
			<float name="sheen_tint" value="0.500000"/>
			<float name="clearcoat" value="0.000000"/>
			<float name="clearcoat_gloss" value="0.173205"/>
			<float name="specular" value="0.500000"/>
		</bsdf>
	</bsdf>
	<bsdf type="diffuse" id="empty-emitter-bsdf">
		<rgb value="0.000000" name="reflectance"/>
	</bsdf>
	<bsdf type="twosided" id="mat-tire">
		<bsdf type="principled">
			<texture type="bitmap" name="base_color">
				<string name="filename" value="textures/base_color.png"/>
				<string name="filter_type" value="nearest"/>
			</texture>
			<float name="spec_tint" value="0.000000"/>
			<float name="spec_trans" value="0.000000"/>
			<texture type="bitmap" name="metallic">
				<string name="filename" value="textures/metallic.png"/>
				<string name="filter_type" value="nearest"/>
			</texture>
			<float name="anisotropic" value="0.000000"/>
			<texture type="bitmap" name="roughness">
				<string name="filename" value="textures/roughness.png"/>
				<string name="filter_type" value="nearest"/>
			</texture>
			<float name="sheen" value="0.000000"/>
			<float name="sheen_tint" value="0.500000"/>
			<float name="clearcoat" value="0.000000"/>
			<float name="clearcoat_gloss" value="0.173205"/>
			<float name="specular" value="0.500000"/>
		</bsdf>
	</bsdf>

<!-- Emitters -->

	<!-- The original's constant environment (the suite's stand-in for its envmap). -->
	<emitter type="constant">
		<rgb name="radiance" value="$env_radiance"/>
	</emitter>
	<!-- One string of fairy lights (of the original's four): its bulbs. -->
	<shape type="ply">
		<string name="filename" value="meshes/Object_2.ply"/>
		<ref id="empty-emitter-bsdf" name="bsdf"/>
		<emitter type="area">
			<rgb value="200.000000 200.000000 200.000000" name="radiance"/>
		</emitter>
	</shape>

<!-- Shapes -->

	<!-- A 1200 x 1200 floor at the height of the original floor mesh (y = 36.2462), facing up. -->
	<shape type="rectangle">
		<transform name="to_world">
			<scale value="600"/>
			<rotate x="1" angle="-90"/>
			<translate value="0 36.2462 0"/>
		</transform>
		<ref id="mat-Floor" name="bsdf"/>
	</shape>
	<shape type="ply">
		<string name="filename" value="meshes/tire.ply"/>
		<ref id="mat-tire" name="bsdf"/>
	</shape>
</scene>
